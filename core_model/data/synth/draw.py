"""Anti-aliased shape masks, and painting them into a region of interest only (speed)."""

from __future__ import annotations

import cv2
import numpy as np

SUB = 4                     # fixed-point bits for sub-pixel polygons


_ARC = (np.cos(np.linspace(0, np.pi / 2, 6)), np.sin(np.linspace(0, np.pi / 2, 6)))


def rounded_rect(x1, y1, x2, y2, r: float) -> np.ndarray:
    """Outline points of a rectangle with corners of radius r."""
    r = max(0.0, min(r, (x2 - x1) / 2, (y2 - y1) / 2))
    if r < 0.5:
        return np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]], np.float64)
    c, s = _ARC
    arcs = [np.stack([x2 - r + r * c, y2 - r + r * s], 1),
            np.stack([x1 + r - r * s, y2 - r + r * c], 1),
            np.stack([x1 + r - r * c, y1 + r - r * s], 1),
            np.stack([x2 - r + r * s, y1 + r - r * c], 1)]
    return np.concatenate(arcs)


def poly_mask(h: int, w: int, polys, value: int = 255, into: np.ndarray | None = None
              ) -> np.ndarray:
    """Filled polygons as a uint8 mask (or drawn into `into` with `value`)."""
    m = np.zeros((h, w), np.uint8) if into is None else into
    pts = [np.round(np.asarray(p, np.float64) * (1 << SUB)).astype(np.int32) for p in polys]
    cv2.fillPoly(m, pts, value, cv2.LINE_AA, SUB)
    return m


def blend(img: np.ndarray, mask: np.ndarray, colour, opacity: float = 1.0) -> None:
    """img = img * (1 - m) + colour * m in place, with m = mask * opacity (float 0..1)."""
    m = (mask * np.float32(opacity))[..., None]
    img *= 1.0 - m
    img += np.asarray(colour, np.float32) * m


def paint_rects(img: np.ndarray, rects, colour, opacity: float = 1.0, r: float = 0.0,
                ring: float = 0.0) -> None:
    """Blend rounded rects (x1, y1, x2, y2) into `img`; with `ring`, only a band that wide
    inside each edge. Rects should not overlap. Only the pixels near each shape are touched:
    a ring is blended as its four sides, not its whole box."""
    h, w = img.shape[:2]
    for x1, y1, x2, y2 in np.asarray(rects, np.float64).reshape(-1, 4):
        x0, y0 = max(0, int(x1) - 1), max(0, int(y1) - 1)
        xe, ye = min(w, int(np.ceil(x2)) + 2), min(h, int(np.ceil(y2)) + 2)
        if xe <= x0 or ye <= y0:
            continue
        m = poly_mask(ye - y0, xe - x0, [rounded_rect(x1 - x0, y1 - y0, x2 - x0, y2 - y0, r)])
        if not ring:
            blend(img[y0:ye, x0:xe], m.astype(np.float32) / 255.0, colour, opacity)
            continue
        poly_mask(0, 0, [rounded_rect(x1 - x0 + ring, y1 - y0 + ring, x2 - x0 - ring,
                                      y2 - y0 - ring, max(0.0, r - ring))], value=0, into=m)
        band = int(np.ceil(ring + max(r - ring, 0))) + 2
        mh, mw = m.shape
        if min(mh, mw) <= 2 * band:
            blend(img[y0:ye, x0:xe], m.astype(np.float32) / 255.0, colour, opacity)
            continue
        for sy, sx in ((slice(0, band), slice(0, mw)), (slice(mh - band, mh), slice(0, mw)),
                       (slice(band, mh - band), slice(0, band)),
                       (slice(band, mh - band), slice(mw - band, mw))):
            part = m[sy, sx]
            if part.size:
                blend(img[y0:ye, x0:xe][sy, sx], part.astype(np.float32) / 255.0, colour,
                      opacity)
