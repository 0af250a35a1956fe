"""The tokenizer's per-word report, its limits and its errors."""

import shutil

import pytest

from core_model.model.tokenizer import (
    EmptyInstructionError,
    InstructionTokenizer,
    NothingToReadError,
    TokenizerError,
)


def test_split_word_is_reported(tokenizer):
    enc = tokenizer.tokenize("Grab the white rectangle small box and put it in the lower right box")
    assert enc.pieces[0] == "[CLS]" and enc.pieces[-1] == "[SEP]"
    rect = next(w for w in enc.words if w.text == "rectangle")
    assert rect.pieces == ["rec", "##tangle"] and rect.split and not rect.unknown
    assert [w.text for w in enc.oov_words] == ["rectangle"]
    assert [enc.pieces[p] for p in rect.positions] == ["rec", "##tangle"]
    assert enc.piece_word[rect.positions[0]] == enc.words.index(rect)


def test_unknown_characters_become_unk_and_are_reported(tokenizer):
    enc = tokenizer.tokenize("赤いペットボトルを右上の箱に移動して")
    unknown = [w.text for w in enc.words if w.unknown]
    assert {"赤", "右", "箱"} <= set(unknown)
    assert all(w.oov for w in enc.words if w.unknown)
    emoji = tokenizer.tokenize("grab the 🍾 please")
    assert [w.text for w in emoji.oov_words] == ["🍾"]


def test_uppercase_is_folded_by_the_uncased_vocabulary(tokenizer):
    assert tokenizer.tokenize("GRAB The Red CAN").ids == tokenizer.tokenize("grab the red can").ids


@pytest.mark.parametrize("text", ["", "   ", "\n\t", "\u200b\x00"])
def test_empty_instruction_is_a_clear_error(tokenizer, text):
    with pytest.raises(EmptyInstructionError, match="empty"):
        tokenizer.tokenize(text)


def test_instruction_without_pieces_is_a_clear_error(tokenizer):
    with pytest.raises(EmptyInstructionError, match="no word pieces"):
        tokenizer.tokenize("\u0301\u0301")   # combining accents alone: stripped by BERT


@pytest.mark.parametrize("text", ["?!.,;:-...!!!", "\U0001F34C \U0001F34C", "@@@ ###"])
def test_instruction_with_nothing_to_read_is_refused(tokenizer, text):
    with pytest.raises(NothingToReadError, match="nothing to read"):
        tokenizer.check_readable(tokenizer.tokenize(text))


def test_some_unknown_words_are_still_read(tokenizer):
    encoding = tokenizer.check_readable(tokenizer.tokenize("grab the \U0001F34C"))
    assert [w.unknown for w in encoding.words] == [False, False, True]


def test_control_characters_separate_words(tokenizer):
    glued = tokenizer.tokenize("grab the red\x00can\u200bnow")
    assert glued.pieces[1:-1] == ["grab", "the", "red", "can", "now"]
    assert [w.text for w in glued.words] == ["grab", "the", "red", "can", "now"]


def test_over_long_instruction_is_truncated_with_a_warning(tokenizer):
    text = " ".join(["grab the red bottle"] * 40)
    with pytest.warns(UserWarning, match="truncated to the first 20"):
        enc = tokenizer.tokenize(text, max_len=20)
    assert len(enc) == 20 and enc.truncated and enc.original_length > 100
    assert enc.pieces[-1] == "[SEP]"
    assert max(p for w in enc.words for p in w.positions) < 19


def test_another_bert_tokenizer_folder_works(tokenizer, tmp_path):
    only_vocab = tmp_path / "vocab-only"
    only_vocab.mkdir()
    shutil.copy(tokenizer.path / "vocab.txt", only_vocab / "vocab.txt")
    other = InstructionTokenizer(only_vocab)
    text = "grab the rectangle"
    assert other.tokenize(text).pieces == tokenizer.tokenize(text).pieces
    assert other.fingerprint() == tokenizer.fingerprint()


def test_a_hub_name_is_refused_with_the_local_alternative():
    with pytest.raises(TokenizerError, match="never downloads.*vocab.txt"):
        InstructionTokenizer("bert-base-uncased")


def test_a_folder_without_vocabulary_is_refused(tmp_path):
    with pytest.raises(TokenizerError, match="neither vocab.txt nor tokenizer.json"):
        InstructionTokenizer(tmp_path)
