"""Typos mended before the model reads an instruction: each word that is neither in the
words the model was trained on nor a whole word of the tokenizer's vocabulary becomes the
closest trained word, if one lies within one edit (words of up to three letters) or two.

WordPiece cuts a misspelt word into pieces the model never saw together ("botom" ->
"bot", "##om"), and one such word cost the demo model about 20 points of top-1
(docs/results.md). A correction needs to know the model's words, so a checkpoint carries them
(`lexicon.json`, written by `tdu data lexicon`). A word the vocabulary holds whole is taken as
meant, so synonyms the training never used ("flask", "tray") pass unchanged; a typo that
happens to be a real word ("tie" for "take") cannot be seen here.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from rapidfuzz import process
from rapidfuzz.distance import OSA, LCSseq

LEXICON_FILE = "lexicon.json"
MIN_COUNT = 20          # rarer training words are mostly the generator's own planted typos
WORD = re.compile(r"[A-Za-z]+")


class LexiconError(ValueError):
    pass


@dataclass(frozen=True)
class Correction:
    wrong: str
    right: str


def count_words(instructions: Iterable[str]) -> Counter:
    return Counter(w.lower() for text in instructions for w in WORD.findall(text))


def instruction_words(records: Iterable) -> Counter:
    """`count_words` over every instruction of the records (a split's `ImageRecord`s)."""
    return count_words(t for r in records for o in r.objects for t in o.instructions)


def frequent_words(counts: Counter, source: str, min_count: int = MIN_COUNT) -> dict[str, int]:
    """The words seen at least `min_count` times, with their counts: a lexicon's words."""
    words = {w: n for w, n in sorted(counts.items()) if n >= min_count}
    if not words:
        raise LexiconError(f"no word occurs {min_count} times in {source}")
    return words


def write_lexicon(folder: str | Path, words: dict[str, int], source: str,
                  min_count: int = MIN_COUNT) -> Path:
    """FOLDER/lexicon.json: `frequent_words` of `source`."""
    path = Path(folder) / LEXICON_FILE
    path.write_text(json.dumps({"source": source, "min_count": min_count, "words": words},
                               indent=0) + "\n")
    return path


class SpellingFix:
    def __init__(self, words: dict[str, int], vocabulary: Iterable[str]):
        self.words = dict(words)
        self.known = set(self.words) | {v for v in vocabulary if v.isalpha()}
        self._choices = list(self.words)

    @classmethod
    def of_checkpoint(cls, folder: str | Path, vocabulary: Iterable[str]) -> SpellingFix | None:
        """The checkpoint's lexicon, or None when it has none (nothing is corrected)."""
        path = Path(folder) / LEXICON_FILE
        if not path.is_file():
            return None
        try:
            words = json.loads(path.read_text())["words"]
        except (ValueError, KeyError, TypeError) as exc:
            raise LexiconError(f"{path} is not a tdu lexicon ({exc}); rewrite it with "
                               f"`tdu data lexicon`") from exc
        if not isinstance(words, dict) or not words:
            raise LexiconError(f"{path} lists no words; rewrite it with `tdu data lexicon`")
        return cls(words, vocabulary)

    def word(self, word: str) -> str:
        """The trained word meant by `word`, in its capitalisation; `word` when it is known or
        nothing is near enough. Among the nearest, a word with the same first letter wins, then
        the one that keeps most of `word`'s letters in order (a typo mostly drops, adds or swaps
        a letter: "btom" is "bottom", not "box"), then the one training saw most often."""
        lower = word.lower()
        if lower in self.known:
            return word
        cap = 1 if len(lower) <= 3 else 2    # two edits turn most short words into others
        near = process.extract(lower, self._choices, scorer=OSA.distance, score_cutoff=cap,
                               limit=None)
        if not near:
            return word
        best = min(near, key=lambda m: (m[1], m[0][0] != lower[0],
                                        -LCSseq.similarity(lower, m[0]), -self.words[m[0]],
                                        m[0]))[0]
        return best.capitalize() if word[0].isupper() else best

    def correct(self, text: str) -> tuple[str, list[Correction]]:
        """The text with every unknown word mended, and what changed, in order."""
        changes: list[Correction] = []

        def mend(match: re.Match) -> str:
            right = self.word(match.group(0))
            if right != match.group(0):
                changes.append(Correction(match.group(0), right))
            return right

        return WORD.sub(mend, text), changes
