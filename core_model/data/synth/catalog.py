"""What objects exist: the fixed list of kinds, their colours, patterns and sizes.

`KINDS` is the soft class label pretraining uses, so its order is part of the dataset format:
append new kinds at the end, never reorder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS: tuple[str, ...] = (
    "bottle", "can", "cup", "box", "tube", "bag", "doll", "ball", "package", "jar",
    "sponge", "brush", "pen", "apple", "banana", "tape", "book", "cloth", "car", "battery",
)

# Named colours as RGB. Objects are painted near these (with a little jitter) so the name stays true.
COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (196, 32, 36), "blue": (36, 84, 188), "green": (44, 142, 64),
    "yellow": (238, 198, 34), "orange": (236, 118, 26), "white": (232, 232, 226),
    "black": (34, 34, 38), "pink": (236, 128, 168), "purple": (118, 60, 158),
    "brown": (124, 78, 44), "grey": (138, 140, 142),
}

PATTERNS: tuple[str, ...] = ("plain", "striped", "dotted", "checked")
SIZES: tuple[str, ...] = ("small", "medium", "large")
SIZE_SCALE = {"small": 0.78, "medium": 1.0, "large": 1.24}

ALL = tuple(COLOURS)


@dataclass(frozen=True)
class KindSpec:
    name: str
    nouns: tuple[str, ...]          # in-vocabulary nouns; the first is the plain one
    length: int                     # tabletop pixels at size "medium" (long side, short side)
    width: int
    colours: tuple[str, ...]
    patterns: tuple[str, ...] = ("plain",)
    elongated: bool = False         # a candidate for the planted ER case (a long diagonal box)
    thin: bool = False              # a candidate for the planted IVI case


CATALOG: dict[str, KindSpec] = {s.name: s for s in (
    KindSpec("bottle", ("bottle",), 96, 34, ("red", "blue", "green", "yellow", "orange", "white",
             "pink"), ("plain", "striped", "dotted"), elongated=True),
    KindSpec("can", ("can", "tin"), 64, 36, ("red", "blue", "green", "yellow", "orange", "white",
             "black", "purple"), ("plain", "striped", "dotted")),
    KindSpec("cup", ("cup", "mug"), 46, 46, ("red", "blue", "green", "yellow", "white", "black",
             "pink", "orange"), ("plain", "striped", "dotted")),
    KindSpec("box", ("box",), 84, 52, ALL, PATTERNS, elongated=True),
    KindSpec("tube", ("tube",), 88, 26, ("red", "blue", "white", "green", "yellow", "pink",
             "orange"), ("plain", "striped"), elongated=True),
    KindSpec("bag", ("bag", "pouch"), 82, 60, ("red", "blue", "green", "yellow", "orange",
             "purple", "pink", "black"), PATTERNS),
    KindSpec("doll", ("doll", "teddy"), 72, 46, ("brown", "pink", "white", "yellow", "blue",
             "grey", "red"), ("plain", "striped", "dotted")),
    KindSpec("ball", ("ball",), 42, 42, ("red", "blue", "green", "yellow", "orange", "white",
             "pink", "purple"), ("plain", "striped", "dotted")),
    KindSpec("package", ("package", "packet", "pack"), 78, 52, ("red", "blue", "green", "yellow",
             "white", "orange", "pink"), ("plain", "striped", "dotted")),
    KindSpec("jar", ("jar",), 50, 50, ("black", "red", "blue", "white", "green", "yellow",
             "brown")),
    KindSpec("sponge", ("sponge",), 56, 36, ("yellow", "green", "blue", "pink", "orange")),
    KindSpec("brush", ("brush",), 88, 14, ("red", "blue", "green", "white", "pink", "purple",
             "yellow", "orange"), ("plain", "striped"), elongated=True, thin=True),
    KindSpec("pen", ("pen", "marker"), 76, 12, ("black", "blue", "red", "green", "yellow",
             "white", "purple", "orange"), ("plain", "striped"), elongated=True, thin=True),
    KindSpec("apple", ("apple",), 42, 42, ("red", "green", "yellow")),
    KindSpec("banana", ("banana",), 84, 30, ("yellow", "green"), elongated=True),
    KindSpec("tape", ("tape",), 46, 46, ("yellow", "white", "blue", "red", "green", "black",
             "grey"), ("plain", "striped")),
    KindSpec("book", ("book", "notebook"), 86, 62, ALL, PATTERNS, elongated=True),
    KindSpec("cloth", ("cloth", "towel"), 80, 58, ("red", "blue", "green", "yellow", "white",
             "pink", "grey", "purple", "orange"), PATTERNS),
    KindSpec("car", ("car",), 62, 30, ("red", "blue", "green", "yellow", "white", "black",
             "orange"), ("plain", "striped")),
    KindSpec("battery", ("battery",), 34, 13, ("black", "blue", "green", "red", "yellow",
             "grey"), ("plain", "striped"), thin=True),
)}

# kind -> the nouns that name it (what an instruction may call it)
KIND_NOUNS: dict[str, tuple[str, ...]] = {k: spec.nouns for k, spec in CATALOG.items()}

assert tuple(CATALOG) == KINDS


def jitter_colour(rng: np.random.Generator, name: str, amount: float = 0.08) -> np.ndarray:
    """The named colour with a small random shift, as float32 RGB in 0..255."""
    base = np.array(COLOURS[name], dtype=np.float32)
    scale = 1.0 + rng.uniform(-amount, amount)
    shift = rng.uniform(-8, 8, size=3)
    return np.clip(base * scale + shift, 0, 255).astype(np.float32)


def contrast_colour(rng: np.random.Generator, name: str) -> str:
    """A second colour for stripes and dots that a reader would not mistake for the main one."""
    light = name in ("white", "yellow", "pink")
    options = [c for c in (("red", "blue", "black") if light else ("white", "white", "yellow"))
               if c != name]
    return str(rng.choice(options))
