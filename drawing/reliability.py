"""The reliability diagram: per confidence bin, how often the decisions in it are right, against
the diagonal a calibrated model would follow; each bin's count, and the ECE in the title."""

from __future__ import annotations

import cv2
import numpy as np

from .text import FONT, ascii_text

BAR = (70, 110, 200)       # accuracy of a bin
GAP = (230, 120, 110)      # between the bar and the diagonal: the miscalibration
DIAGONAL = (120, 120, 120)


def reliability_diagram(edges: np.ndarray, accuracy: np.ndarray, counts: np.ndarray,
                        ece: float, title: str = "", size: int = 480) -> np.ndarray:
    """An RGB uint8 square picture `size` px wide. `edges` [B + 1] bound the confidence bins on
    [0, 1], `accuracy` [B] (nan where a bin is empty) and `counts` [B] describe each bin, as
    core_model.scoring.calibration.reliability gives them."""
    edges, accuracy, counts = (np.asarray(a, dtype=np.float64) for a in (edges, accuracy, counts))
    bins = len(counts)
    if edges.shape != (bins + 1,) or accuracy.shape != (bins,) or bins == 0:
        raise ValueError(f"expected edges [B + 1], accuracy [B] and counts [B], got "
                         f"{list(edges.shape)}, {list(accuracy.shape)}, {list(counts.shape)}")
    if (np.diff(edges) <= 0).any() or edges[0] < 0 or edges[-1] > 1:
        raise ValueError("bin edges rise from 0 to 1")
    filled = counts > 0
    if (counts < 0).any() or not np.isfinite(accuracy[filled]).all() \
            or (accuracy[filled] < 0).any() or (accuracy[filled] > 1).any():
        raise ValueError("counts are >= 0 and a filled bin's accuracy lies in [0, 1]")
    if size < 200:
        raise ValueError(f"a diagram needs at least 200 px, not {size}")
    s = size / 480
    img = np.full((size, size, 3), 255, np.uint8)
    left, right, top, bottom = int(52 * s), size - int(16 * s), int(40 * s), size - int(44 * s)

    def x(v: float) -> int:
        return int(round(left + v * (right - left)))

    def y(v: float) -> int:
        return int(round(bottom - v * (bottom - top)))

    for k in np.flatnonzero(filled):
        lo, hi, acc = edges[k], edges[k + 1], accuracy[k]
        cv2.rectangle(img, (x(lo), y(acc)), (x(hi) - 1, bottom), BAR, -1)
        centre = (lo + hi) / 2
        if abs(centre - acc) * (bottom - top) >= 1:
            cv2.rectangle(img, (x(lo), y(max(acc, centre))), (x(hi) - 1, y(min(acc, centre))),
                          GAP, 1)
        text = str(int(counts[k]))
        (tw, _), _ = cv2.getTextSize(text, FONT, 0.3 * s, 1)
        cv2.putText(img, text, ((x(lo) + x(hi) - tw) // 2, y(acc) - int(4 * s)), FONT, 0.3 * s,
                    (0, 0, 0), 1, cv2.LINE_AA)
    cv2.line(img, (x(0), y(0)), (x(1), y(1)), DIAGONAL, 1, cv2.LINE_AA)
    cv2.rectangle(img, (left, top), (right, bottom), (0, 0, 0), 1)
    for v in (0.0, 0.25, 0.5, 0.75, 1.0):
        cv2.putText(img, f"{v:g}", (x(v) - int(8 * s), bottom + int(16 * s)), FONT, 0.4 * s,
                    (0, 0, 0), 1, cv2.LINE_AA)
        cv2.putText(img, f"{v:g}", (int(8 * s), y(v) + int(4 * s)), FONT, 0.4 * s, (0, 0, 0), 1,
                    cv2.LINE_AA)
    cv2.putText(img, "confidence max(p, 1-p)", (x(0.3), size - int(10 * s)), FONT, 0.45 * s,
                (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ascii_text(f"{title}  ECE {ece:.4f} ({bins} bins)".strip()),
                (left, int(26 * s)), FONT, 0.5 * s, (0, 0, 0), 1, cv2.LINE_AA)
    return img
