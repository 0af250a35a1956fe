"""Instruction noise and the robustness sets: edit counts, held-out synonyms, absent objects."""

import re

import numpy as np
import pytest

from core_model.data import noise
from core_model.data.noise import (
    PARAPHRASE_SYNONYMS,
    TRAIN_SYNONYMS,
    absent_instruction,
    noisy_instruction,
    paraphrase,
    replace_phrases,
    typo_instruction,
)
from core_model.data.perturb import perturb_split
from core_model.data.synth import catalog, grammar

from .conftest import split_lines


def distance(a: str, b: str) -> int:
    """Damerau-Levenshtein distance (unrestricted: an edit may follow another on the same
    letters), the count of `edit_word`'s deletions, insertions, substitutions and swaps."""
    last_row: dict[str, int] = {}
    big = len(a) + len(b)
    d = np.full((len(a) + 2, len(b) + 2), big, int)
    d[1:, 1] = range(len(a) + 1)
    d[1, 1:] = range(len(b) + 1)
    for i in range(1, len(a) + 1):
        last_col = 0
        for j in range(1, len(b) + 1):
            k, cost = last_row.get(b[j - 1], 0), int(a[i - 1] != b[j - 1])
            d[i + 1, j + 1] = min(d[i, j] + cost, d[i + 1, j] + 1, d[i, j + 1] + 1,
                                  d[k, last_col] + (i - k - 1) + 1 + (j - last_col - 1))
            if not cost:
                last_col = j
        last_row[a[i - 1]] = i
    return int(d[-1, -1])


def test_typos_edit_one_or_two_content_words_by_at_most_their_edit_count():
    text = "Please fetch the large striped notebook in the bottom left box."
    assert distance("box", "bxao") == 2 and distance("ca", "abc") == 2
    counts = set()
    for seed in range(200):
        new, done = typo_instruction(text, np.random.default_rng(seed))
        before, after = text.split(" "), new.split(" ")
        assert len(after) == len(before)
        changed = [k for k, (a, b) in enumerate(zip(before, after, strict=True)) if a != b]
        assert 1 <= len(done) <= 2
        assert changed == [k for k, _ in done]          # exactly the reported words changed
        for k, edits in done:
            assert before[k].lower() not in noise.FUNCTION_WORDS
            assert 1 <= edits <= 2
            assert 1 <= distance(before[k], after[k]) <= edits
        counts.add(len(done))
    assert counts == {1, 2}
    assert typo_instruction("a to the", np.random.default_rng(0)) == ("a to the", [])


def grammar_words() -> set[str]:
    """Every word the generator can write: the grammar's phrase tables and the catalogue."""
    words: set[str] = set()

    def walk(value):
        if isinstance(value, str):
            words.update(re.findall(r"[a-z]+", value.lower()))
        elif isinstance(value, dict):
            for k, v in value.items():
                walk(k)
                walk(v)
        elif isinstance(value, (tuple, list)):
            for v in value:
                walk(v)

    for module in (grammar, catalog):
        for name, value in vars(module).items():
            if name.isupper():
                walk(value)
    for spec in catalog.CATALOG.values():
        walk(spec.nouns)
    return words


def new_words(table: dict[str, tuple[str, ...]], known: set[str]) -> dict[str, set[str]]:
    return {r: set(r.split()) - known for options in table.values() for r in options}


def test_synonym_lists_bring_words_the_grammar_never_writes_and_share_none():
    known = grammar_words()
    assert {"grab", "notebook", "beside", "container"} <= known   # the crawl sees the tables
    train, held_out = new_words(TRAIN_SYNONYMS, known), new_words(PARAPHRASE_SYNONYMS, known)
    assert all(train.values()), [r for r, w in train.items() if not w]
    assert all(held_out.values()), [r for r, w in held_out.items() if not w]
    assert not set().union(*train.values()) & set().union(*held_out.values())
    assert all(set(p.split()) <= known for p in (*TRAIN_SYNONYMS, *PARAPHRASE_SYNONYMS))


def test_phrases_are_replaced_once_longest_first_and_never_twice():
    rng = np.random.default_rng(0)
    text, n = paraphrase("Fetch the cup next to the notebook in the left bin.", rng)
    assert text == "go and get the tumbler alongside the notepad in the left tray."
    assert n == 5
    # the kind "can", not the verb of "can u"; a bin noun only after a position word
    assert replace_phrases("hey can u get the red can", {"can": ("tin",)}, rng)[0] == \
        "hey can u get the red tin"
    assert replace_phrases("the red box in the left box", TRAIN_SYNONYMS, rng)[0] == \
        "the red box in the left crate"
    assert replace_phrases("grab the bag next to the cup", TRAIN_SYNONYMS, rng, at_most=1)[1] == 1


def test_noise_kinds_keep_the_content_words_where_they_should():
    text = "Please grab the red cup in the upper left box."
    seen = set()
    for seed in range(60):
        new, kind = noisy_instruction(text, np.random.default_rng(seed))
        seen.add(kind)
        if kind in ("drop", "terse"):
            assert {"red", "cup", "upper", "left"} <= set(re.findall(r"\w+", new.lower()))
        if kind == "swap":
            assert sorted(new.split()) == sorted(text.split())
    assert seen == set(noise.NOISE_KINDS)


def test_absent_instruction_names_a_kind_or_colour_the_scene_lacks():
    nouns = {k: s.nouns for k, s in catalog.CATALOG.items()}
    colours = tuple(catalog.COLOURS)
    for seed in range(20):
        rng = np.random.default_rng(seed)
        new = absent_instruction("Grab the red notebook next to the cup.", {"kind": "book"},
                                 {"book", "cup"}, {"red"}, nouns, colours, rng)
        noun = new.split()[3]
        kind = next(k for k, n in nouns.items() if noun in n)
        assert kind not in {"book", "cup", "box"} and new.endswith("next to the cup.")
        new = absent_instruction("The grey one.", {"colour": "grey"}, {"cup"}, {"grey", "red"},
                                 nouns, colours, rng)
        assert new.split()[1] not in {"grey", "gray", "red"}
    # a box is also the bin noun: left alone
    assert absent_instruction("the box in the left box", {"kind": "box"}, set(), set(), nouns,
                              colours, np.random.default_rng(0)) is None


def test_perturbed_sets(generated, tmp_path):
    source = split_lines(generated)
    typo = perturb_split(generated, tmp_path / "typo", "typo")
    assert typo["instructions_out"] == typo["instructions_in"]
    relation = perturb_split(generated, tmp_path / "rel", "relation")
    assert 0 < relation["instructions_out"] < relation["instructions_in"]
    absent = perturb_split(generated, tmp_path / "absent", "absent")
    assert absent["instructions_out"] > 0.5 * absent["instructions_in"]
    for a, b in zip(source, split_lines(tmp_path / "typo"), strict=True):
        for oa, ob in zip(a["objects"], b["objects"], strict=True):
            assert all(x != y for x, y in zip(oa["instructions"], ob["instructions"],
                                              strict=True))
    for record in split_lines(tmp_path / "rel"):
        for obj in record["objects"]:
            if obj["instructions"]:
                twins = [o for o in record["objects"] if o is not obj and o["kind"] ==
                         obj["kind"] and o["attributes"]["colour"] == obj["attributes"]["colour"]]
                assert twins and all(i["needs_context"] for i in obj["instruction_info"])
    for record in split_lines(tmp_path / "absent"):
        kinds = {o["kind"] for o in record["objects"]}
        for obj in record["objects"]:
            assert all(i["absent"] for i in obj["instruction_info"])
    assert (tmp_path / "typo" / "image_file").resolve() == (generated / "image_file").resolve()
    assert perturb_split(generated, tmp_path / "typo", "typo", overwrite=True) == typo
    with pytest.raises(FileExistsError):
        perturb_split(generated, tmp_path / "typo", "typo")
    assert kinds
