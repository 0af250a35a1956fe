"""Pixels for the viewer, drawn with OpenCV: boxes coloured by p(target), legends, heatmaps.

Everything here is a pure function of arrays (RGB uint8 in and out), so the same pictures serve
the live page, screenshots and tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
DISPLAY_MAX_SIDE = 1024   # the page never needs more; keeps JPEG updates a few ms
MAX_UPSCALE = 2.0
LEGEND_WIDTH = 90         # at a 600 px high image; legends scale with the image


def colormap_lut(name: str = "viridis") -> np.ndarray:
    """[256, 3] uint8 RGB lookup table of an OpenCV colour map (viridis, inferno, ...)."""
    code = getattr(cv2, f"COLORMAP_{name.upper()}")
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8).reshape(-1, 1), code)
    return lut[:, 0, ::-1].copy()


VIRIDIS = colormap_lut("viridis")
INFERNO = colormap_lut("inferno")


def colours(values: np.ndarray, lut: np.ndarray = VIRIDIS) -> np.ndarray:
    """Values in [0, 1] -> [N, 3] uint8 RGB."""
    idx = np.clip(np.round(np.asarray(values, dtype=np.float64) * 255), 0, 255).astype(int)
    return lut[idx]


def ascii_text(text: str) -> str:
    """OpenCV's Hershey fonts draw ASCII only; anything else would come out as '???'."""
    return text.encode("ascii", "replace").decode()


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


def tint_regions(image: np.ndarray, boxes: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Darken the image outside attended boxes and tint them with inferno by weight/max
    (max over overlapping boxes), so 'where does this word look' reads at a glance."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.max() if w.max() > 0 else w
    heat = np.zeros(image.shape[:2], dtype=np.float64)
    for (x1, y1, x2, y2), v in zip(np.round(boxes).astype(int), w, strict=True):
        heat[y1:y2, x1:x2] = np.maximum(heat[y1:y2, x1:x2], v)
    tint = INFERNO[np.round(heat * 255).astype(np.uint8)].astype(np.float64)
    shade = (0.3 + 0.7 * heat)[..., None]
    out = image.astype(np.float64) * shade * 0.7 + tint * 0.3 * (heat[..., None] > 0)
    return np.clip(out, 0, 255).astype(np.uint8)


def draw_boxes(image: np.ndarray, boxes: np.ndarray, probs: np.ndarray | None, *,
               threshold: float = 0.0, hide_below: bool = False, best: int | None = None,
               selected: int | None = None) -> np.ndarray:
    """Boxes (display pixels) outlined in viridis(p) with 'r<k> p' tags; below `threshold` they
    are dimmed (or hidden), the best one is thicker and tagged BEST, the selected one ringed."""
    out = image.copy()
    s = max(image.shape[:2]) / 800
    thick, font = max(1, round(2 * s)), 0.45 * s
    order = range(len(boxes)) if probs is None else np.argsort(probs, kind="stable")
    if selected is not None:      # a white ring outside the box; tags are drawn over it
        x1, y1, x2, y2 = (int(round(v)) for v in boxes[selected])
        pad = thick * 2
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (0, 0, 0), thick * 3)
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (255, 255, 255), thick)
    for k in order:
        x1, y1, x2, y2 = (int(round(v)) for v in boxes[k])
        if probs is None:
            cv2.rectangle(out, (x1, y1), (x2, y2), (200, 200, 200), thick)
            continue
        p = float(probs[k])
        colour = tuple(int(c) for c in colours([p])[0])
        below = p < threshold
        if below and hide_below and k != selected:
            continue
        if below:
            dim = tuple(int(0.4 * c + 0.6 * 128) for c in colour)
            cv2.rectangle(out, (x1, y1), (x2, y2), dim, 1)
            continue
        width = thick * 2 if k == best else thick
        cv2.rectangle(out, (x1, y1), (x2, y2), (0, 0, 0), width + 2)
        cv2.rectangle(out, (x1, y1), (x2, y2), colour, width)
        _tag(out, f"{'BEST ' if k == best else ''}r{k} {p:.3f}", (x1, y1), colour, font)
    return out


def _tag(img: np.ndarray, text: str, corner: tuple[int, int], colour: tuple[int, ...],
         scale: float) -> None:
    (tw, th), base = cv2.getTextSize(text, FONT, scale, 1)
    x, y = corner
    y = y - th - base - 2 if y - th - base - 2 >= 0 else y
    cv2.rectangle(img, (x, y), (x + tw + 4, y + th + base + 2), colour, -1)
    ink = (0, 0, 0) if sum(colour) > 330 else (255, 255, 255)
    cv2.putText(img, text, (x + 2, y + th + 1), FONT, scale, ink, 1, cv2.LINE_AA)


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
