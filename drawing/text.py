"""Text on pictures: OpenCV's Hershey font, and the filled tag that labels a box."""

from __future__ import annotations

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX


def ascii_text(text: str) -> str:
    """OpenCV's Hershey fonts draw ASCII only; anything else would come out as '???'."""
    return text.encode("ascii", "replace").decode()


def tag_size(text: str, scale: float) -> tuple[int, int]:
    """(width, height) in pixels of the filled tag `tag` draws for `text`."""
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    return tw + 4, th + base + 4


def tag_at(img: np.ndarray, text: str, rect: tuple[int, int, int, int],
           colour: tuple[int, ...], scale: float, ink: tuple[int, ...] | None = None) -> None:
    """A filled label filling `rect` (from tag_size). `ink` None: black or white, whichever
    reads on `colour`."""
    x1, y1, x2, y2 = rect
    if ink is None:
        ink = (0, 0, 0) if sum(colour) > 330 else (255, 255, 255)
    (_, th), _ = cv2.getTextSize(text, FONT, scale, 1)
    cv2.rectangle(img, (x1, y1), (x2 - 1, y2 - 1), colour, -1)
    cv2.putText(img, text, (x1 + 2, y1 + th + 2), FONT, scale, ink, 1, cv2.LINE_AA)


def tag(img: np.ndarray, text: str, corner: tuple[int, int], colour: tuple[int, ...],
        scale: float, *, below: bool = False, ink: tuple[int, ...] | None = None) -> None:
    """A filled label at a box corner: above its top edge, or below its bottom edge, moved
    inside the image when it would fall off."""
    w, h = tag_size(text, scale)
    x = min(max(corner[0], 0), max(img.shape[1] - w, 0))
    y = corner[1] + 2 if below else corner[1] - h - 2
    y = min(max(y, 0), img.shape[0] - h)
    tag_at(img, text, (x, y, x + w, y + h), colour, scale, ink)
