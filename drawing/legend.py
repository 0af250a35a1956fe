"""Colour-bar legends and the canvas that puts them to the right of an image."""

from __future__ import annotations

import cv2
import numpy as np

from .palette import INFERNO, VIRIDIS, colours
from .text import FONT, ascii_text

LEGEND_WIDTH = 90         # at a 600 px high image; legends scale with the image


def legend(height: int, title: str, lut: np.ndarray = VIRIDIS,
           marker: float | None = None, top_label: str = "1") -> np.ndarray:
    """A vertical colour bar, `top_label` (1) at the top and 0 at the bottom, with ticks and a
    title, sized to the image height; `marker` draws the threshold on it."""
    s = max(height / 600, 0.6)
    width = int(LEGEND_WIDTH * s)
    strip = np.full((height, width, 3), 255, np.uint8)
    top, bottom, x1, x2 = int(30 * s), height - int(12 * s), int(8 * s), int(30 * s)
    ramp = np.linspace(1, 0, max(2, bottom - top))
    strip[top:bottom, x1:x2] = colours(ramp, lut)[:, None, :]
    cv2.rectangle(strip, (x1, top), (x2, bottom - 1), (0, 0, 0), 1)
    cv2.putText(strip, ascii_text(title), (int(3 * s), int(18 * s)), FONT, 0.45 * s, (0, 0, 0),
                1, cv2.LINE_AA)
    for v in (0.0, 0.25, 0.5, 0.75, 1.0):
        y = int(round(bottom - 1 - v * (bottom - top - 1)))
        text = top_label if v == 1 else f"{v:g}"
        cv2.line(strip, (x2, y), (x2 + int(5 * s), y), (0, 0, 0), 1)
        cv2.putText(strip, text, (x2 + int(8 * s), y + int(5 * s)), FONT, 0.42 * s, (0, 0, 0),
                    1, cv2.LINE_AA)
    if marker is not None:
        y = int(round(bottom - 1 - marker * (bottom - top - 1)))
        cv2.line(strip, (int(2 * s), y), (x2 + int(3 * s), y), (220, 0, 0), max(2, int(2 * s)))
    return strip


def compose(image: np.ndarray, *strips: np.ndarray) -> np.ndarray:
    """The image with legend strips to its right (strips are cut or padded to its height)."""
    h = image.shape[0]
    parts = [image]
    for s in strips:
        s = s[:h] if s.shape[0] >= h else np.pad(s, ((0, h - s.shape[0]), (0, 0), (0, 0)),
                                                  constant_values=255)
        parts.append(s)
    return np.concatenate(parts, axis=1)


def attention_legend(height: int, shown: bool = True, title: str = "attn") -> np.ndarray:
    """The box tint's colour bar (inferno, 0 to the max; `title`: what tints, attention by
    default); blank when not `shown` but as wide, so the canvas keeps its size while no word is
    picked."""
    strip = legend(height, title, INFERNO, top_label="max")
    if not shown:
        strip[:] = 255
    return strip
