"""Instructions as people type them: typos, dropped and swapped words, synonyms, terse and
casual rewrites, and instructions that name an object the scene does not hold.

Training draws from `noisy_instruction` (`tdu train --instruction-noise P`) and
`absent_instruction` (`--absent P`); the robustness sets of `tdu data perturb` draw from
`typo_instruction`, `paraphrase` and `absent_instruction`. There are two synonym lists:
TRAIN_SYNONYMS may be read in training, PARAPHRASE_SYNONYMS only by the paraphrase set, so
that set measures words no training step saw. tests/test_noise.py checks that the two lists
share no word and that neither uses a word the grammar (core_model/data/synth/grammar.py)
produces.
"""

from __future__ import annotations

import re

import numpy as np

# Words never edited by a typo: a typo in "the" is noise nobody types on purpose to test.
FUNCTION_WORDS = frozenset(
    "the a an and to of in on into it me you please could u i at by then".split())
LETTERS = "abcdefghijklmnopqrstuvwxyz"
# Physical neighbours on a QWERTY keyboard: the substitutions people make.
KEY_NEIGHBOURS = {
    "q": "wa", "w": "qes", "e": "wrd", "r": "etf", "t": "ryg", "y": "tuh", "u": "yij",
    "i": "uok", "o": "ipl", "p": "ol", "a": "qsz", "s": "adwx", "d": "sfec", "f": "dgrv",
    "g": "fhtb", "h": "gjyn", "j": "hkum", "k": "jli", "l": "kop", "z": "xas", "x": "zcs",
    "c": "xvd", "v": "cbf", "b": "vng", "n": "bmh", "m": "nj"}

# phrase -> replacements; matched on word boundaries, lower case. Bin nouns only after a
# position word, so "the red box" (the kind) stays a box.
TRAIN_SYNONYMS: dict[str, tuple[str, ...]] = {
    "grab": ("snatch",), "fetch": ("retrieve",), "pick up": ("lift",), "bring me": ("pass me",),
    "book": ("journal",), "notebook": ("journal",), "cloth": ("rag",), "towel": ("rag",),
    "bag": ("sack",), "can": ("canister",), "package": ("parcel",), "doll": ("figure",),
    "cup": ("beaker",), "mug": ("beaker",), "sponge": ("scourer",), "pen": ("felt pen",),
    "battery": ("cell",), "jar": ("pot",), "car": ("toy car",), "ball": ("sphere",),
    "bottle": ("water bottle",), "tape": ("roll of tape",),
    "next to": ("adjacent to",), "near": ("nearby",), "left of": ("leftward of",),
    "right of": ("rightward of",), "on the far left of": ("furthest left in",),
    "on the far right of": ("furthest right in",),
    "left box": ("left crate",), "right box": ("right crate",), "left bin": ("left crate",),
    "right bin": ("right crate",), "left container": ("left crate",),
    "right container": ("right crate",),
}
PARAPHRASE_SYNONYMS: dict[str, tuple[str, ...]] = {
    "grab": ("obtain",), "fetch": ("go and get",), "take": ("collect",), "get": ("acquire",),
    "pick up": ("gather",), "hand me": ("deliver",), "give me": ("supply",),
    "book": ("notepad",), "notebook": ("notepad",), "cloth": ("napkin",), "towel": ("napkin",),
    "bag": ("satchel",), "can": ("soda",), "package": ("packaging",), "doll": ("figurine",),
    "cup": ("tumbler",), "mug": ("tumbler",), "battery": ("accumulator",), "jar": ("vessel",),
    "car": ("automobile",), "ball": ("orb",), "bottle": ("flagon",), "apple": ("fruit",),
    "next to": ("alongside",), "beside": ("alongside",), "close to": ("neighbouring",),
    "left of": ("westward of",), "right of": ("eastward of",),
    "on the far left of": ("at the leftmost end of",),
    "on the far right of": ("at the rightmost end of",),
    "left box": ("left tray",), "right box": ("right tray",), "left bin": ("left tray",),
    "right bin": ("right tray",), "left container": ("left tray",),
    "right container": ("right tray",),
}

# Dropped by the terse rewrite: what a hurried user leaves out.
TERSE_DROP = frozenset("the a an please could you u i want need just hey ok yo thanks "
                       "then and it".split())


def edit_word(word: str, rng: np.random.Generator) -> str:
    """One character edit that changes the word: delete, insert, keyboard substitution or swap
    of two neighbours. The first letter is kept, as in most real typos."""
    for _ in range(8):
        j = int(rng.integers(1, len(word)))
        op = int(rng.integers(4))
        if op == 0:
            out = word[:j] + word[j + 1:]
        elif op == 1:
            out = word[:j] + LETTERS[int(rng.integers(26))] + word[j:]
        elif op == 2:
            near = KEY_NEIGHBOURS.get(word[j].lower(), LETTERS)
            out = word[:j] + near[int(rng.integers(len(near)))] + word[j + 1:]
        else:
            if j >= len(word) - 1:
                continue
            out = word[:j] + word[j + 1] + word[j] + word[j + 2:]
        if out != word:
            return out
    return word + LETTERS[int(rng.integers(26))]


def typo_spots(words: list[str]) -> list[int]:
    """Indices of the content words (3+ letters, not a function word) a typo may hit."""
    return [k for k, w in enumerate(words)
            if len(w.strip(".,?!")) >= 3 and w.strip(".,?!").isalpha()
            and w.strip(".,?!").lower() not in FUNCTION_WORDS]


def typo_instruction(text: str, rng: np.random.Generator, max_words: int = 2,
                     max_edits: int = 2) -> tuple[str, list[tuple[int, int]]]:
    """1..max_words content words each given 1..max_edits character edits; returns the text and
    (word index, edits) per word changed (empty when the text has no content word)."""
    words = text.split(" ")
    spots = typo_spots(words)
    if not spots:
        return text, []
    chosen = rng.choice(spots, size=min(len(spots), int(rng.integers(1, max_words + 1))),
                        replace=False)
    done = []
    for k in sorted(int(c) for c in chosen):
        word = words[k]
        core = word.rstrip(".,?!")
        tail = word[len(core):]
        edits = int(rng.integers(1, max_edits + 1))
        original = core
        while core == original:        # two edits may undo each other ("ab" -> "ba" -> "ab")
            core = original
            for _ in range(edits):
                core = edit_word(core, rng)
        words[k] = core + tail
        done.append((k, edits))
    return " ".join(words), done


def replace_phrases(text: str, table: dict[str, tuple[str, ...]], rng: np.random.Generator,
                    at_most: int | None = None) -> tuple[str, int]:
    """Replace phrases of `table` in one left-to-right pass (the longest phrase wins where two
    start together, and a replacement is never replaced again), at most `at_most` of them;
    returns the text and how many were replaced."""
    alternatives = "|".join(re.escape(p) for p in sorted(table, key=len, reverse=True))
    # "can u get the ...": the verb, not the kind
    pattern = re.compile(rf"\b(?:{alternatives})\b(?! (?:u|you)\b)", re.IGNORECASE)
    replaced = 0

    def swap(match: re.Match) -> str:
        nonlocal replaced
        if at_most is not None and replaced >= at_most:
            return match.group(0)
        options = table[match.group(0).lower()]
        replaced += 1
        return options[int(rng.integers(len(options)))]

    return pattern.sub(swap, text), replaced


def paraphrase(text: str, rng: np.random.Generator) -> tuple[str, int]:
    """Every phrase of PARAPHRASE_SYNONYMS replaced (words training never reads)."""
    return replace_phrases(text, PARAPHRASE_SYNONYMS, rng)


def terse(text: str) -> str:
    """"Please fetch the large book in the bottom left box." -> "large book in bottom left
    box": lower case, no punctuation, no politeness or articles."""
    words = re.sub(r"[.,?!]", "", text.lower()).split()
    kept = [w for w in words if w not in TERSE_DROP]
    return " ".join(kept) if kept else text


NOISE_KINDS = ("typo", "drop", "swap", "synonym", "terse")


def noisy_instruction(text: str, rng: np.random.Generator) -> tuple[str, str]:
    """One kind of noise, drawn uniformly from NOISE_KINDS; returns (text, kind). A dropped
    word is a function word, so the instruction keeps its meaning; a swap exchanges two
    neighbouring words."""
    kind = NOISE_KINDS[int(rng.integers(len(NOISE_KINDS)))]
    words = text.split(" ")
    if kind == "typo":
        return typo_instruction(text, rng, max_words=2, max_edits=1)[0], kind
    if kind == "drop":
        spots = [k for k, w in enumerate(words) if w.lower().strip(".,?!") in TERSE_DROP]
        if spots:
            del words[int(spots[int(rng.integers(len(spots)))])]
        return " ".join(words), kind
    if kind == "swap" and len(words) > 2:
        k = int(rng.integers(len(words) - 1))
        words[k], words[k + 1] = words[k + 1], words[k]
        return " ".join(words), kind
    if kind == "synonym":
        return replace_phrases(text, TRAIN_SYNONYMS, rng, at_most=2)[0], kind
    return terse(text), "terse"


def absent_instruction(text: str, mentions: dict, present_kinds: set[str],
                       present_colours: set[str], kinds: dict[str, tuple[str, ...]],
                       colours: tuple[str, ...], rng: np.random.Generator) -> str | None:
    """The instruction with its target's kind noun (or, with no kind named, its colour) changed
    to one the scene does not contain: no candidate is meant. `kinds` maps each kind to its
    nouns. None where the text names neither in a way that can be swapped. Boxes are left
    alone: "box" is also the bin noun."""
    kind = mentions.get("kind")
    if kind is not None and kind != "box":
        absent = sorted(k for k in kinds if k not in present_kinds and k != "box")
        for noun in sorted(kinds.get(kind, ()), key=len, reverse=True):
            pattern = re.compile(rf"\b{re.escape(noun)}\b", re.IGNORECASE)
            if absent and pattern.search(text):
                new = kinds[absent[int(rng.integers(len(absent)))]][0]
                return pattern.sub(new, text, count=1)
        return None
    colour = mentions.get("colour")
    if colour is not None:
        absent = sorted(c for c in colours if c not in present_colours)
        pattern = re.compile(rf"\b{'gr[ae]y' if colour == 'grey' else re.escape(colour)}\b",
                             re.IGNORECASE)
        if absent and pattern.search(text):
            return pattern.sub(absent[int(rng.integers(len(absent)))], text, count=1)
    return None
