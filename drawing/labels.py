"""Where box tags go so that no tag hides another: each tag takes the first free spot around
its box, in the order given (best and selected first), and a tag with no free spot is left
out rather than drawn over one already placed."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

Rect = tuple[int, int, int, int]     # x1, y1, x2, y2 in pixels, x2/y2 exclusive


def overlaps(a: Rect, b: Rect) -> bool:
    """Whether two rectangles share a pixel (touching edges do not)."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def spots(box: Sequence[float], size: tuple[int, int]) -> list[Rect]:
    """Candidate rectangles of a `size` (w, h) tag for `box`, in the order tried: inside its
    top edge, above it, below it, left of it, right of it."""
    x1, y1, x2, y2 = (int(round(v)) for v in box)
    w, h = size
    return [(x1, y1, x1 + w, y1 + h), (x1, y1 - h, x1 + w, y1), (x1, y2, x1 + w, y2 + h),
            (x1 - w, y1, x1, y1 + h), (x2, y1, x2 + w, y1 + h)]


def inside(rect: Rect, height: int, width: int) -> Rect:
    """The rectangle shifted into the image (a box at an edge keeps its tag on the page)."""
    x1, y1, x2, y2 = rect
    dx = max(-x1, 0) or min(width - x2, 0)
    dy = max(-y1, 0) or min(height - y2, 0)
    return x1 + dx, y1 + dy, x2 + dx, y2 + dy


def place_labels(boxes: np.ndarray, sizes: dict[int, tuple[int, int]], order: Iterable[int],
                 shape: tuple[int, int], reserved: Sequence[Rect] = ()) -> dict[int, Rect]:
    """Box k -> the rectangle of its tag, for the boxes in `order` that have a spot (shifted
    into the image, `shape` = height, width) free of the tags placed before and of
    `reserved`."""
    height, width = shape[:2]
    taken: list[Rect] = list(reserved)
    placed: dict[int, Rect] = {}
    for k in order:
        for rect in spots(boxes[k], sizes[k]):
            rect = inside(rect, height, width)
            if not any(overlaps(rect, t) for t in taken):
                placed[k] = rect
                taken.append(rect)
                break
    return placed
