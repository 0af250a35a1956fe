"""Dataset formats: one reader per on-disk layout, found by looking at a folder.

Everything that reads a split goes through `read_split`, so a new format is one file with a
reader (root, split, **options) -> Split and one `register_format` line at the end of this one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from . import pfnpic
from .pfnpic import DatasetError, Split


class SplitReader(Protocol):
    def __call__(self, root: Path, split: str, **options) -> Split: ...


@dataclass(frozen=True)
class Format:
    name: str
    detect: Callable[[Path], bool]   # does this folder hold data in this format?
    read: SplitReader
    layout: str                      # what detect looks for, for the error on an unknown folder


FORMATS: dict[str, Format] = {}


def register_format(name: str, detect: Callable[[Path], bool], read: SplitReader, *,
                    layout: str) -> None:
    """Add a format; `read_split` tries the formats' `detect` in registration order."""
    if name in FORMATS or name == "auto":
        raise ValueError(f"dataset format name {name!r} is taken")
    FORMATS[name] = Format(name, detect, read, layout)


def detect_format(root: str | Path) -> str:
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset folder {root} does not exist")
    for fmt in FORMATS.values():
        if fmt.detect(root):
            return fmt.name
    known = "; ".join(f"{f.name} ({f.layout})" for f in FORMATS.values())
    raise DatasetError(f"{root} is in no known dataset format; the known formats are: {known}")


def read_split(root: str | Path, split: str, format: str = "auto", **options) -> Split:
    """One split of the dataset in `root`; `options` go to the format's reader (for PFN-PIC:
    val_images, seed, decode)."""
    root = Path(root)
    if format == "auto":
        format = detect_format(root)
    elif format not in FORMATS:
        raise DatasetError(f"unknown dataset format {format!r}; the known formats are: "
                           f"{', '.join(FORMATS)}")
    return FORMATS[format].read(root, split, **options)


register_format("pfnpic", pfnpic.is_pfnpic, pfnpic.load_split, layout=pfnpic.LAYOUT)
