"""Synthetic PFN-PIC-like (tabletop) and WRS-like (room) benchmarks, drawn with OpenCV.

`generate(domain, out, images, seed)` writes a dataset; `make_image(domain, seed, index)`
returns one record and its PNG. `KINDS` is the fixed list of object kinds.
"""

from .catalog import KINDS
from .dataset import DOMAINS, SPLITS, VERSION, SynthError, generate, make_image

__all__ = ["DOMAINS", "KINDS", "SPLITS", "VERSION", "SynthError", "generate", "make_image"]
