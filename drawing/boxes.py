"""Boxes on an image (display pixels): coloured by p(target) for an instruction, with a
dataset sample's target and scored candidate on top; an attention tint over the attended
boxes."""

from __future__ import annotations

import cv2
import numpy as np

from .palette import BLUE, GREEN, INFERNO, SUGGESTED, colours
from .text import tag

WHITE = (255, 255, 255)


def draw_boxes(image: np.ndarray, boxes: np.ndarray, probs: np.ndarray | None, *,
               threshold: float = 0.0, hide_below: bool = False, best: int | None = None,
               selected: int | None = None, skip: int | None = None) -> np.ndarray:
    """Boxes outlined in viridis(p) with 'r<k> p' tags; below `threshold` they are dimmed (or
    hidden), the best one is thicker and tagged BEST, the selected one ringed; `skip` is left
    for the caller to draw its own way."""
    out = image.copy()
    s = max(image.shape[:2]) / 800
    thick, font = max(1, round(2 * s)), 0.45 * s
    order = range(len(boxes)) if probs is None else np.argsort(probs, kind="stable")
    order = [int(k) for k in order if k != skip]
    if selected is not None:      # a white ring outside the box; tags are drawn over it
        x1, y1, x2, y2 = (int(round(v)) for v in boxes[selected])
        pad = thick * 2
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (0, 0, 0), thick * 3)
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), WHITE, thick)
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
        tag(out, f"{'BEST ' if k == best else ''}r{k} {p:.3f}", (x1, y1), colour, font)
    return out


def draw_sample(image: np.ndarray, boxes: np.ndarray, probs: np.ndarray, candidate: int,
                target: np.ndarray, label: str, *, threshold: float = 0.5, best: int | None = None,
                ringed: int | None = None, named: dict[int, str] | None = None) -> np.ndarray:
    """The scene's regions coloured by p as draw_boxes does, the regions a suggestion names
    framed in magenta and tagged (`named`: region -> text), a white ring round `ringed` (the
    region whose attention is shown when it is another), then the paper's pair on top: the
    target box green and thick, the candidate blue over it (a correct candidate shows as blue
    inside green) tagged `label`."""
    s = max(image.shape[:2]) / 800
    thick, font = max(2, round(3 * s)), 0.45 * s
    out = draw_boxes(image, boxes, probs, threshold=threshold, best=best, skip=candidate)
    for k, text in (named or {}).items():
        x1, y1, x2, y2 = np.round(boxes[k]).astype(int)
        pad = 2 * thick
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), SUGGESTED, thick)
        tag(out, text, (int(x1 - pad), int(y2 + pad)), SUGGESTED, font, below=True, ink=WHITE)
    if ringed is not None:
        x1, y1, x2, y2 = np.round(boxes[ringed]).astype(int)
        pad = thick
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (0, 0, 0), thick + 2)
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), WHITE, 1)
    t = np.round(target).astype(int)
    cv2.rectangle(out, tuple(t[:2]), tuple(t[2:]), GREEN, thick * 2)
    c = np.round(boxes[candidate]).astype(int)
    cv2.rectangle(out, tuple(c[:2]), tuple(c[2:]), BLUE, thick)
    tag(out, "target", (int(t[0]), int(t[3])), GREEN, font, below=True, ink=WHITE)
    tag(out, label, (int(c[0]), int(c[1])), BLUE, font, ink=WHITE)
    return out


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
