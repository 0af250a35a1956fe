"""How the page shows an image: scaled to fit, with the legends to its right, and a click on the
canvas mapped back to the image's pixels."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

DISPLAY_MAX_SIDE = 1024   # the page never needs more; keeps JPEG updates a few ms
MAX_UPSCALE = 2.0


@dataclass(frozen=True)
class Display:
    """How an image is shown: scaled to DISPLAY_MAX_SIDE (small ones at most MAX_UPSCALE
    times, so box tags stay legible), legend strips to its right."""

    scale: float          # display pixels per image pixel
    width: int            # of the scaled image (the canvas is wider by the legends)
    height: int

    @classmethod
    def fit(cls, width: int, height: int, max_side: int = DISPLAY_MAX_SIDE) -> Display:
        scale = min(MAX_UPSCALE, max_side / max(width, height))
        return cls(scale, max(1, round(width * scale)), max(1, round(height * scale)))

    def to_image(self, x: float, y: float) -> tuple[float, float] | None:
        """Canvas pixel -> image pixel, or None when it falls on a legend."""
        if not (0 <= x < self.width and 0 <= y < self.height):
            return None
        return x / self.scale, y / self.scale


def scaled_image(image: np.ndarray, display: Display) -> np.ndarray:
    if display.scale == 1.0:
        return image.copy()
    interpolation = cv2.INTER_AREA if display.scale < 1 else cv2.INTER_LINEAR
    return cv2.resize(image, (display.width, display.height), interpolation=interpolation)
