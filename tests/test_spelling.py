import json
import subprocess
import sys

import numpy as np
import pytest

from core_model import Scorer, TargetDependentUniter, make_config
from core_model.data.spelling import (
    LEXICON_FILE,
    Correction,
    LexiconError,
    SpellingFix,
    count_words,
    frequent_words,
    write_lexicon,
)

from .conftest import random_scene

TRAINED = ("grab the red bottle in the bottom left box, take the cup on the right, "
           "the ball next to the pink notebook").split()


@pytest.fixture()
def fix(tokenizer) -> SpellingFix:
    words = {w.strip(","): 50 for w in TRAINED}
    words["box"] = 90            # a tie at one edit goes to the word training saw most
    words["bag"] = 40
    return SpellingFix(words, tokenizer.whole_words())


def test_typos_become_the_trained_word_they_are_nearest(fix):
    text, changes = fix.correct("Grrab the red botle in the botom lfet bx.")
    assert text == "Grab the red bottle in the bottom left box."
    assert changes == [Correction("Grrab", "Grab"), Correction("botle", "bottle"),
                       Correction("botom", "bottom"), Correction("lfet", "left"),
                       Correction("bx", "box")]
    assert fix.word("bax") == "box"        # one edit from box (90) and from bag (40): box wins


def test_among_equally_near_words_the_one_that_keeps_the_typed_letters_wins(fix):
    # "btom" is two edits from "bottom" and from the commoner "box"; only "bottom" holds all of
    # its letters in order
    assert fix.word("btom") == "bottom"
    assert fix.word("bote") == "bottle"    # two from "bottle" and "box" alike


def test_among_equally_near_words_the_same_first_letter_wins(tokenizer):
    fix = SpellingFix({"cat": 10, "mat": 90}, tokenizer.whole_words())
    assert fix.word("cmat") == "cat"       # one edit from either; frequency alone says "mat"
    assert fix.word("xmat") == "mat"


def test_real_words_and_far_typos_stay_as_written(fix):
    # whole words of the vocabulary that training never used are meant: synonyms pass
    for text in ("fetch the crimson flask on the tray", "grab the red bottle"):
        assert fix.correct(text) == (text, [])
    assert fix.word("lfte") == "left"      # two edits in four letters
    assert fix.word("xbg") == "xbg"        # two edits from "bag", and three letters: one only
    assert fix.word("xqzvw") == "xqzvw"    # nothing near


def test_the_scorer_reads_the_mended_instruction_and_keeps_the_typed_one(tokenizer, fix):
    model = TargetDependentUniter(make_config("tiny")).eval()
    scene = random_scene(4, model.config.feature_dim)
    mending, as_written = Scorer(model, tokenizer, spelling=fix), Scorer(model, tokenizer)
    typed = "grab the red botle"
    result = mending.score(scene, typed)
    np.testing.assert_allclose(result.probs, as_written.score(scene, "grab the red bottle").probs,
                               atol=1e-6)
    assert result.instruction == typed
    assert result.encoding.corrections == [Correction("botle", "bottle")]
    assert "bottle" in result.encoding.pieces
    plain = as_written.score(scene, typed)
    assert plain.encoding.corrections == [] and "bottle" not in plain.encoding.pieces


def test_a_checkpoint_carries_its_lexicon_and_a_broken_one_is_named(tmp_path, tokenizer):
    counts = count_words(["grab the bottle", "Grab the BOTTLE", "the botlte"])
    assert counts["bottle"] == 2 and counts["grab"] == 2
    path = write_lexicon(tmp_path, frequent_words(counts, "three lines", min_count=2),
                         "three lines", min_count=2)
    assert json.loads(path.read_text())["words"] == {"bottle": 2, "grab": 2, "the": 3}
    loaded = SpellingFix.of_checkpoint(tmp_path, tokenizer.whole_words())
    assert loaded.word("botlte") == "bottle"     # seen once: a typo, not a word to keep
    with pytest.raises(LexiconError, match="no word occurs 9 times"):
        frequent_words(counts, "three lines", min_count=9)
    (tmp_path / LEXICON_FILE).write_text("{not json")
    with pytest.raises(LexiconError, match="tdu data lexicon"):
        SpellingFix.of_checkpoint(tmp_path, tokenizer.whole_words())
    assert SpellingFix.of_checkpoint(tmp_path / "elsewhere", tokenizer.whole_words()) is None


def test_tdu_data_lexicon_writes_the_training_words(tmp_path):
    """The command reads the training split of a dataset folder into CHECKPOINT/lexicon.json."""
    from core_model.data.synth.dataset import generate
    from core_model.model.checkpoint import save_checkpoint
    from core_model.model.tokenizer import InstructionTokenizer
    generated = tmp_path / "tab"
    generate("tabletop", generated, 3, seed=5, progress=False, fractions=(1, 0, 0))
    folder = save_checkpoint(tmp_path / "ck", TargetDependentUniter(make_config("tiny")),
                             InstructionTokenizer())
    run = subprocess.run([sys.executable, "-m", "core_model.cli", "data", "lexicon",
                          str(generated), "--checkpoint", str(folder), "--min-count", "1"],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    words = json.loads((folder / LEXICON_FILE).read_text())["words"]
    assert words["the"] > 1 and all(w.isalpha() and w.islower() for w in words)
    missing = subprocess.run([sys.executable, "-m", "core_model.cli", "data", "lexicon",
                              str(generated), "--checkpoint", str(tmp_path / "none")],
                             capture_output=True, text=True)
    assert missing.returncode == 2 and "error:" in missing.stderr
