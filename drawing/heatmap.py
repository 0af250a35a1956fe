"""A labelled heatmap of an attention matrix (word pieces x regions, or the whole sequence)."""

from __future__ import annotations

import cv2
import numpy as np

from .palette import INFERNO, colours
from .text import FONT, ascii_text


def heatmap(matrix: np.ndarray, row_labels: list[str], col_labels: list[str], *,
            blocks: tuple[int, ...] = (), highlight: int | None = None,
            max_px: int = 720) -> np.ndarray:
    """A labelled [rows x cols] heatmap (inferno, scaled to the matrix max) with lines between
    the sequence `blocks` (e.g. text | target | regions) and an optional highlighted column."""
    m = np.asarray(matrix, dtype=np.float64)
    rows, cols = m.shape
    cell = int(np.clip(max_px // max(rows, cols), 4, 18))
    font = 0.3 if cell < 10 else 0.36
    labels_r = [ascii_text(t)[:14] for t in row_labels]
    labels_c = [ascii_text(t)[:14] for t in col_labels]
    pad_l = max(cv2.getTextSize(t, FONT, font, 1)[0][0] for t in labels_r) + 8
    pad_t = max(cv2.getTextSize(t, FONT, font, 1)[0][0] for t in labels_c) + 8
    top = m.max() if m.max() > 0 else 1.0
    cells = colours(m / top, INFERNO)
    grid = np.repeat(np.repeat(cells, cell, axis=0), cell, axis=1)
    out = np.full((pad_t + rows * cell + 4, pad_l + cols * cell + 4, 3), 255, np.uint8)
    out[pad_t:pad_t + rows * cell, pad_l:pad_l + cols * cell] = grid
    for b in blocks:
        cv2.line(out, (pad_l + b * cell, pad_t), (pad_l + b * cell, pad_t + rows * cell),
                 (0, 200, 255), 1)
        cv2.line(out, (pad_l, pad_t + b * cell), (pad_l + cols * cell, pad_t + b * cell),
                 (0, 200, 255), 1)
    if highlight is not None:
        cv2.rectangle(out, (pad_l + highlight * cell, pad_t),
                      (pad_l + (highlight + 1) * cell - 1, pad_t + rows * cell - 1),
                      (80, 255, 80), 1)
    step = max(1, int(np.ceil(11 / cell)))   # skip labels that would overlap
    for i in range(0, rows, step):
        (tw, _), _ = cv2.getTextSize(labels_r[i], FONT, font, 1)
        cv2.putText(out, labels_r[i], (pad_l - tw - 4, pad_t + i * cell + cell // 2 + 4), FONT,
                    font, (0, 0, 0), 1, cv2.LINE_AA)
    top_strip = np.full((out.shape[1], pad_t, 3), 255, np.uint8)  # drawn sideways, then rotated
    for j in range(0, cols, step):
        y = pad_l + j * cell + cell // 2 + 4
        cv2.putText(top_strip, labels_c[j], (4, y), FONT, font, (0, 0, 0), 1, cv2.LINE_AA)
    rotated = cv2.rotate(top_strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    out[:pad_t, pad_l:] = rotated[:, pad_l:]
    return out
