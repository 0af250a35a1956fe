"""Boxes on an image (display pixels): coloured by p(target) for an instruction, with a
dataset sample's target and scored candidate on top; an attention tint over the attended
boxes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from .labels import Rect, inside, place_labels, spots
from .palette import BLUE, GREEN, INFERNO, SUGGESTED, colours
from .text import tag_at, tag_size

WHITE = (255, 255, 255)
NOTE = (255, 228, 120)       # the banner that says what the boxes do not show


def halo(colour: tuple[int, ...]) -> tuple[int, int, int]:
    """The line drawn either side of an outline: dark round bright colours, light round dark
    ones, so a low-p (dark purple) box shows on a dark background too."""
    return (0, 0, 0) if sum(colour) > 330 else (235, 235, 235)


def outline(img: np.ndarray, box: np.ndarray, colour: tuple[int, ...], width: int) -> None:
    """A box outlined in `colour` with a 1 px contrasting halo on each side."""
    x1, y1, x2, y2 = (int(round(v)) for v in box)
    cv2.rectangle(img, (x1, y1), (x2, y2), halo(colour), width + 2)
    cv2.rectangle(img, (x1, y1), (x2, y2), colour, width)


def scales(shape: tuple[int, ...]) -> tuple[int, float]:
    """(outline width, font scale) for an image: both grow with it (800 px: 2 px, 0.45)."""
    s = max(shape[:2]) / 800
    return max(1, round(2 * s)), 0.45 * s


def drawn(probs: np.ndarray | None, n: int, *, threshold: float, hide_below: bool,
          selected: int | None, skip: int | None, grouped: Mapping[int, int] | None
          ) -> list[int]:
    """The boxes draw_boxes outlines, lowest p first (so the best ends on top)."""
    order = range(n) if probs is None else np.argsort(probs, kind="stable")
    keep = [int(k) for k in order if k != skip and (grouped is None or k in grouped)]
    if probs is not None and hide_below:
        keep = [k for k in keep if probs[k] >= threshold]
    if selected is not None and selected != skip and selected not in keep:
        keep.append(selected)
    return keep


def note_rect(shape: tuple[int, ...], note: str) -> Rect:
    """Where the banner goes: centred along the top edge."""
    w, h = tag_size(note, scales(shape)[1])
    x = max((shape[1] - w) // 2, 0)
    return x, 0, x + w, h


def box_tags(boxes: np.ndarray, probs: np.ndarray | None, shape: tuple[int, ...], *,
             threshold: float = 0.0, hide_below: bool = False, best: int | None = None,
             selected: int | None = None, skip: int | None = None,
             grouped: Mapping[int, int] | None = None, note: str | None = None,
             reserved: Sequence[Rect] = ()) -> dict[int, tuple[str, Rect]]:
    """Box k -> (tag text, rectangle) for the tags draw_boxes draws: the best and the selected
    box first, then the others at or above `threshold` by falling p, each where it hides no
    tag placed before it nor a `reserved` rectangle (labels.place_labels); a box with no free
    spot stays untagged. `grouped` (head box -> boxes merged into it) adds "+n" to a head's
    tag."""
    if probs is None:
        return {}
    visible = drawn(probs, len(boxes), threshold=threshold, hide_below=hide_below,
                    selected=selected, skip=skip, grouped=grouped)
    first = [k for k in (best, selected) if k is not None and k in visible]
    rest = [k for k in reversed(visible) if probs[k] >= threshold and k not in first]
    order = list(dict.fromkeys(first + rest))
    font = scales(shape)[1]
    texts = {k: f"{'BEST ' if k == best else ''}r{k} {float(probs[k]):.3f}"
             + (f" +{grouped[k]}" if grouped and grouped.get(k) else "") for k in order}
    reserved = [*reserved, *([note_rect(shape, note)] if note else [])]
    rects = place_labels(boxes, {k: tag_size(t, font) for k, t in texts.items()}, order,
                         shape[:2], reserved)
    return {k: (texts[k], rect) for k, rect in rects.items()}


def draw_boxes(image: np.ndarray, boxes: np.ndarray, probs: np.ndarray | None, *,
               threshold: float = 0.0, hide_below: bool = False, best: int | None = None,
               selected: int | None = None, skip: int | None = None,
               grouped: Mapping[int, int] | None = None, note: str | None = None,
               reserved: Sequence[Rect] = ()) -> np.ndarray:
    """Boxes outlined in viridis(p) inside a contrasting halo, tagged 'r<k> p' where a tag
    hides no other (box_tags); below `threshold` they are dimmed and untagged (or hidden),
    the best one is thicker and tagged BEST, the selected one ringed; `skip` is left for the
    caller to draw its own way; `grouped` draws only those head boxes; `note` is a banner
    along the top edge; p tags keep off the `reserved` rectangles (the caller's own tags)."""
    out = image.copy()
    thick, font = scales(image.shape)
    if selected is not None:      # a white ring outside the box; tags are drawn over it
        x1, y1, x2, y2 = (int(round(v)) for v in boxes[selected])
        pad = thick * 2
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (0, 0, 0), thick * 3)
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), WHITE, thick)
    for k in drawn(probs, len(boxes), threshold=threshold, hide_below=hide_below,
                   selected=selected, skip=skip, grouped=grouped):
        if probs is None:
            outline(out, boxes[k], (200, 200, 200), thick)
            continue
        colour = tuple(int(c) for c in colours([float(probs[k])])[0])
        if probs[k] < threshold:
            outline(out, boxes[k], tuple(int(0.4 * c + 0.6 * 128) for c in colour), 1)
        else:
            outline(out, boxes[k], colour, thick * 2 if k == best else thick)
    for k, (text, rect) in box_tags(boxes, probs, image.shape, threshold=threshold,
                                    hide_below=hide_below, best=best, selected=selected,
                                    skip=skip, grouped=grouped, note=note,
                                    reserved=reserved).items():
        tag_at(out, text, rect, tuple(int(c) for c in colours([float(probs[k])])[0]), font)
    if note:
        tag_at(out, note, note_rect(image.shape, note), NOTE, font, ink=(0, 0, 0))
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
    tags = sample_tags(boxes, candidate, target, label, named, image.shape, font)
    out = draw_boxes(image, boxes, probs, threshold=threshold, best=best, skip=candidate,
                     reserved=[rect for _, rect, _ in tags])
    for k in named or {}:
        x1, y1, x2, y2 = np.round(boxes[k]).astype(int)
        pad = 2 * thick
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), SUGGESTED, thick)
    if ringed is not None:
        x1, y1, x2, y2 = np.round(boxes[ringed]).astype(int)
        pad = thick
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (0, 0, 0), thick + 2)
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), WHITE, 1)
    t = np.round(target).astype(int)
    cv2.rectangle(out, tuple(t[:2]), tuple(t[2:]), GREEN, thick * 2)
    c = np.round(boxes[candidate]).astype(int)
    cv2.rectangle(out, tuple(c[:2]), tuple(c[2:]), BLUE, thick)
    for text, rect, colour in tags:
        tag_at(out, text, rect, colour, font, ink=WHITE)
    return out


def sample_tags(boxes: np.ndarray, candidate: int, target: np.ndarray, label: str,
                named: Mapping[int, str] | None, shape: tuple[int, ...], font: float
                ) -> list[tuple[str, Rect, tuple[int, int, int]]]:
    """(text, rectangle, colour) of draw_sample's own tags, the candidate's first, then
    "target" and the suggestion's: laid out by labels.place_labels like the p tags, which
    then keep off them. A tag with no free spot still goes in its box's first spot: these
    say what the sample is."""
    items = [(boxes[candidate], label, BLUE), (np.asarray(target, np.float64), "target", GREEN)]
    items += [(boxes[k], text, SUGGESTED) for k, text in (named or {}).items()]
    frames = np.array([box for box, _, _ in items], np.float64).reshape(-1, 4)
    sizes = {i: tag_size(text, font) for i, (_, text, _) in enumerate(items)}
    rects = place_labels(frames, sizes, range(len(items)), shape[:2])
    return [(text, rects.get(i) or inside(spots(frames[i], sizes[i])[0], *shape[:2]),
             colour) for i, (_, text, colour) in enumerate(items)]


def tint_regions(image: np.ndarray, boxes: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Darken the image outside attended boxes and tint them with inferno by weight/max
    (max over overlapping boxes), so 'where does this word look' reads at a glance. The heat is
    kept as 256 levels and looked up, in float32, so a redraw of a large picture stays cheap."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.max() if w.max() > 0 else w
    level = np.zeros(image.shape[:2], dtype=np.uint8)
    for (x1, y1, x2, y2), v in zip(np.round(boxes).astype(int),
                                   np.round(np.clip(w, 0, 1) * 255).astype(np.uint8), strict=True):
        np.maximum(level[y1:y2, x1:x2], v, out=level[y1:y2, x1:x2])
    heat = np.arange(256) / 255
    shade = ((0.3 + 0.7 * heat) * 0.7).astype(np.float32)
    tint = (INFERNO * 0.3 * (heat > 0)[:, None]).astype(np.float32)
    out = image * shade[level][..., None] + tint[level]
    return np.clip(out, 0, 255).astype(np.uint8)
