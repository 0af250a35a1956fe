"""A line chart of curves over k = 0 .. K steps (the faithfulness benchmark's deletion and
insertion curves, bench/bench_faithfulness.py), drawn with OpenCV like the other pictures."""

from __future__ import annotations

import cv2
import numpy as np

from .text import FONT, ascii_text

# Distinct on white and in greyscale order: one per series, cycled past the tenth.
SERIES = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
          (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def line_chart(curves: dict[str, np.ndarray], title: str = "", x_label: str = "k",
               y_label: str = "p", size: tuple[int, int] = (480, 360)) -> np.ndarray:
    """An RGB uint8 picture (width, height = `size`) of each named curve [K + 1] against
    k = 0 .. K, y on [0, 1], with the legend to the right of the plot."""
    if not curves:
        raise ValueError("a chart needs at least one curve")
    values = {name: np.asarray(c, dtype=np.float64) for name, c in curves.items()}
    lengths = {len(c) for c in values.values()}
    if len(lengths) != 1 or lengths == {1} or any(c.ndim != 1 for c in values.values()):
        raise ValueError(f"curves are 1-d, all of one length >= 2; got lengths "
                         f"{sorted(lengths)}")
    if any(not np.isfinite(c).all() for c in values.values()):
        raise ValueError("curves must be finite")
    width, height = size
    if width < 320 or height < 180:
        raise ValueError(f"a chart needs at least 320 x 180 px, not {width} x {height}")
    steps = lengths.pop() - 1
    img = np.full((height, width, 3), 255, np.uint8)
    left, right, top, bottom = 44, width - 150, 40, height - 36

    def point(k: int, v: float) -> tuple[int, int]:
        return (int(round(left + k / steps * (right - left))),
                int(round(bottom - np.clip(v, 0, 1) * (bottom - top))))

    cv2.rectangle(img, (left, top), (right, bottom), (0, 0, 0), 1)
    for v in (0.0, 0.5, 1.0):
        cv2.putText(img, f"{v:g}", (8, point(0, v)[1] + 4), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for k in range(steps + 1):
        cv2.putText(img, str(k), (point(k, 0)[0] - 4, bottom + 16), FONT, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
    cv2.putText(img, ascii_text(x_label), ((left + right) // 2 - 10, height - 6), FONT, 0.45,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ascii_text(y_label), (8, top - 8), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ascii_text(title), (left, 18), FONT, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for i, (name, c) in enumerate(values.items()):
        colour = SERIES[i % len(SERIES)]
        pts = np.array([point(k, v) for k, v in enumerate(c)], np.int32)
        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
        y = top + 14 + 16 * i
        cv2.line(img, (right + 8, y - 4), (right + 26, y - 4), colour, 2, cv2.LINE_AA)
        cv2.putText(img, ascii_text(name), (right + 30, y), FONT, 0.4, (0, 0, 0), 1,
                    cv2.LINE_AA)
    return img
