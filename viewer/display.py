"""How the page shows an image: scaled to fit, with the legends to its right, and a click or a
dragged rectangle on the canvas mapped back to the image's pixels."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from viser.transforms import SO3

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


def screen_to_plane(position, wxyz, fov: float, aspect: float, sx: float, sy: float
                    ) -> np.ndarray | None:
    """Where the camera ray through screen point (sx, sy) (0..1, OpenCV: y down) meets the
    z = 0 plane of the image mesh, in world units; None when it runs parallel or away. viser's
    camera is a pinhole with vertical `fov`, its orientation `wxyz` the OpenCV camera frame
    (x right, y down, z forward) in world coordinates; a rectangle drag reports only screen
    corners, so the page casts their rays itself."""
    t = np.tan(fov / 2)
    ray = SO3(np.asarray(wxyz, np.float64)).as_matrix() @ np.array(
        [(2 * sx - 1) * t * aspect, (2 * sy - 1) * t, 1.0])
    origin = np.asarray(position, np.float64)
    if abs(ray[2]) < 1e-12 or -origin[2] / ray[2] <= 0:
        return None
    return origin + (-origin[2] / ray[2]) * ray
