"""The thumbnail grid: a page of the view's samples as tiles on one canvas, which tile a click
on it hits, and a cache of decoded images so a page of tiles from a few images reads each
once. Nothing here knows about viser (the page shows the canvas as its scene image)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from core_model.scoring.predictions import Prediction
from drawing.palette import BLUE
from drawing.tiles import sample_tile

WHITE = (255, 255, 255)


@dataclass(frozen=True)
class GridLayout:
    """`cols` x `rows` tiles of `tile_w` x (`tile_h` + `caption`) pixels, `gap` pixels apart
    and round the edge."""

    cols: int = 4
    rows: int = 3
    tile_w: int = 240
    tile_h: int = 180
    caption: int = 20
    gap: int = 8

    def __post_init__(self):
        if min(self.cols, self.rows, self.tile_w, self.tile_h) < 1 or min(self.caption,
                                                                         self.gap) < 0:
            raise ValueError(f"a grid needs at least one tile of at least 1 px: {self}")

    @property
    def per_page(self) -> int:
        return self.cols * self.rows

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the canvas."""
        return (self.gap + self.cols * (self.tile_w + self.gap),
                self.gap + self.rows * (self.tile_h + self.caption + self.gap))

    def origin(self, slot: int) -> tuple[int, int]:
        """Top-left pixel of tile `slot` (row by row)."""
        row, col = divmod(slot, self.cols)
        return (self.gap + col * (self.tile_w + self.gap),
                self.gap + row * (self.tile_h + self.caption + self.gap))

    def slot_at(self, x: float, y: float) -> int | None:
        """The tile under canvas pixel (x, y); None in a gap or off the canvas."""
        col, dx = divmod(x - self.gap, self.tile_w + self.gap)
        row, dy = divmod(y - self.gap, self.tile_h + self.caption + self.gap)
        if not (0 <= col < self.cols and 0 <= row < self.rows and dx < self.tile_w
                and dy < self.tile_h + self.caption):
            return None
        return int(row) * self.cols + int(col)

    def page_of(self, pos: int) -> int:
        return pos // self.per_page


class ImageCache:
    """The last `size` decoded images by name; `load` reads one that is not here."""

    def __init__(self, load: Callable[[str], np.ndarray], size: int = 16):
        self.load, self.size = load, size
        self.images: OrderedDict[str, np.ndarray] = OrderedDict()
        self.lock = threading.Lock()

    def get(self, name: str) -> np.ndarray:
        with self.lock:
            if name in self.images:
                self.images.move_to_end(name)
                return self.images[name]
        image = self.load(name)
        with self.lock:
            self.images[name] = image
            while len(self.images) > self.size:
                self.images.popitem(last=False)
        return image


def grid_canvas(layout: GridLayout, samples: Sequence[Prediction], images: ImageCache,
                current: int | None = None) -> np.ndarray:
    """Tiles of up to `layout.per_page` samples, each captioned with its id and p (the
    file's); tile `current` framed in blue."""
    if len(samples) > layout.per_page:
        raise ValueError(f"{len(samples)} samples for a page of {layout.per_page} tiles")
    width, height = layout.size
    out = np.full((height, width, 3), WHITE, np.uint8)
    for slot, r in enumerate(samples):
        x, y = layout.origin(slot)
        out[y:y + layout.tile_h + layout.caption, x:x + layout.tile_w] = sample_tile(
            images.get(r.image_file), np.asarray(r.target_box), np.asarray(r.cand_box),
            f"{r.id} p={r.p:.3f}", layout.tile_w, layout.tile_h, layout.caption)
        if slot == current:
            g = layout.gap // 2
            cv2.rectangle(out, (x - g, y - g), (x + layout.tile_w + g - 1,
                                                y + layout.tile_h + layout.caption + g - 1),
                          BLUE, max(2, g))
    return out
