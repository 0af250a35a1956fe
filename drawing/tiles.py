"""A sample as a thumbnail: the image cropped round its target and candidate boxes, the target
green and the candidate blue (the convention of drawing/boxes.py's draw_sample), a caption
strip under it."""

from __future__ import annotations

import cv2
import numpy as np

from .palette import BLUE, GREEN
from .text import FONT, ascii_text

BACKGROUND = (236, 236, 236)


def crop_box(boxes: np.ndarray, width: int, height: int, margin: float = 0.2) -> np.ndarray:
    """The union of `boxes` [K, 4] grown by `margin` of its size on each side (at least 8 px),
    clipped to the image: [x1, y1, x2, y2] integers with x2 > x1, y2 > y1."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    x1, y1 = b[:, 0].min(), b[:, 1].min()
    x2, y2 = b[:, 2].max(), b[:, 3].max()
    mx, my = max(8.0, margin * (x2 - x1)), max(8.0, margin * (y2 - y1))
    out = np.array([np.floor(x1 - mx), np.floor(y1 - my), np.ceil(x2 + mx), np.ceil(y2 + my)])
    out = np.clip(out, 0, [width - 1, height - 1, width, height]).astype(int)
    out[2:] = np.maximum(out[2:], out[:2] + 1)
    return out


def sample_tile(image: np.ndarray, target: np.ndarray, candidate: np.ndarray, caption: str,
                width: int, height: int, caption_height: int = 20) -> np.ndarray:
    """[height + caption_height, width, 3]: the crop round both boxes, scaled to fit
    width x height (grey bars keep its aspect), the two boxes drawn, `caption` below."""
    h, w = image.shape[:2]
    x1, y1, x2, y2 = crop_box(np.stack([target, candidate]), w, h)
    crop = image[y1:y2, x1:x2]
    scale = min(width / crop.shape[1], height / crop.shape[0])
    cw, ch = max(1, round(crop.shape[1] * scale)), max(1, round(crop.shape[0] * scale))
    out = np.full((height + caption_height, width, 3), BACKGROUND, np.uint8)
    ox, oy = (width - cw) // 2, (height - ch) // 2
    out[oy:oy + ch, ox:ox + cw] = cv2.resize(crop, (cw, ch), interpolation=cv2.INTER_AREA
                                             if scale < 1 else cv2.INTER_LINEAR)
    for box, colour, thick in ((target, GREEN, 3), (candidate, BLUE, 2)):
        b = (np.asarray(box, np.float64) - [x1, y1, x1, y1]) * scale + [ox, oy, ox, oy]
        b = np.round(b).astype(int)
        cv2.rectangle(out, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), colour, thick)
    cv2.putText(out, ascii_text(caption), (4, height + caption_height - 6), FONT, 0.42,
                (0, 0, 0), 1, cv2.LINE_AA)
    return out
