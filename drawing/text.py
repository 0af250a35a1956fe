"""Text on pictures: OpenCV's Hershey font, and the filled tag that labels a box."""

from __future__ import annotations

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX


def ascii_text(text: str) -> str:
    """OpenCV's Hershey fonts draw ASCII only; anything else would come out as '???'."""
    return text.encode("ascii", "replace").decode()


def tag(img: np.ndarray, text: str, corner: tuple[int, int], colour: tuple[int, ...],
        scale: float, *, below: bool = False, ink: tuple[int, ...] | None = None) -> None:
    """A filled label at a box corner: above its top edge, or below its bottom edge, moved
    inside the image when it would fall off. `ink` None: black or white, whichever reads on
    `colour`."""
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    h = th + base + 4
    x = min(max(corner[0], 0), max(img.shape[1] - tw - 4, 0))
    y = corner[1] + 2 if below else corner[1] - h - 2
    y = min(max(y, 0), img.shape[0] - h)
    if ink is None:
        ink = (0, 0, 0) if sum(colour) > 330 else (255, 255, 255)
    cv2.rectangle(img, (x, y), (x + tw + 4, y + h), colour, -1)
    cv2.putText(img, text, (x + 2, y + th + 2), FONT, scale, ink, 1, cv2.LINE_AA)
