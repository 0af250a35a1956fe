"""The PFN-PIC-like scene: a top-down photo of four translucent bins on a carpet, ~20 objects.

Bins are named like PFN-PIC's `dest_box`: tl, tr, bl, br. Objects lie on white paper inside the
bins, turned any way, some touching; look-alike twins (same kind, colour, pattern and size) are
planted so that instructions must use location or relations. ER and IVI objects are planted on
purpose (a long thing diagonal over its neighbours, a tiny or thin thing) and labelled by the
rules in `world`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from ..synth import texture
from .catalog import CATALOG, KINDS, SIZES
from .compose import Placement, Stage
from .draw import paint_rects, poly_mask, rounded_rect
from .sprites import Painter, Sprite, object_sprite
from .world import SceneObject, SynthScene, settle

NEAR_SHARE = 0.035     # "next to" distance, as a share of the width
WIDTH, HEIGHT = 640, 512
BOXES = ("tl", "tr", "bl", "br")
PLASTIC = np.array([200, 206, 212], np.float32)
ELONGATED = tuple(k for k in KINDS if CATALOG[k].elongated)
THIN = tuple(k for k in KINDS if CATALOG[k].thin)
P_ER, P_IVI = 0.45, 0.45          # chance that an image gets a planted ER / IVI object
SCALE = 1.2                       # catalog sizes -> pixels in this 640 x 512 view
PAD = 10                          # margin around a bin's overlay (its clip sticks out)
BIN = (242, 235, 7.0, 12.5)       # a bin's width, height, rim and wall, in pixels


@dataclass
class Bin:
    name: str
    x1: float
    y1: float
    x2: float
    y2: float
    rim: float
    wall: float

    def inset(self, d: float) -> tuple[float, float, float, float]:
        return (self.x1 + d, self.y1 + d, self.x2 - d, self.y2 - d)

    @property
    def floor(self) -> tuple[float, float, float, float]:
        return self.inset(self.rim + self.wall)


def _bins(rng: np.random.Generator) -> list[Bin]:
    """The same four bins every time (as in PFN-PIC), put down a little differently."""
    x0, y0 = 58 + rng.uniform(-14, 14), 14 + rng.uniform(-6, 6)
    bw, bh, rim, wall = BIN
    gap = rng.uniform(3, 8)
    out = []
    for name in BOXES:
        col, row = (name[1] == "r"), (name[0] == "b")
        x1 = round(x0 + col * (bw + gap) + rng.uniform(-2, 2))
        y1 = round(y0 + row * (bh + gap) + rng.uniform(-2, 2))
        out.append(Bin(name, x1, y1, x1 + bw, y1 + bh, rim, wall))
    return out


@lru_cache(maxsize=2)
def _bin_overlay(mirrored: bool) -> tuple[np.ndarray, np.ndarray]:
    """One bin's plastic (rim, see-through walls, floor margin, ribs, a clip on the left side)
    as premultiplied colour and alpha, `PAD` px of margin around. Every bin is the same
    product, so this is drawn once; right-hand bins get it mirrored."""
    bw, bh, rim, wall = BIN
    tint = PLASTIC
    p = Painter(bw + 2 * PAD, bh + 2 * PAD)
    outer = (PAD, PAD, PAD + bw, PAD + bh)

    def inset(d: float) -> tuple[float, float, float, float]:
        return (outer[0] + d, outer[1] + d, outer[2] - d, outer[3] - d)

    def ring(d: float, width: float, r: float) -> np.ndarray:
        x1, y1, x2, y2 = inset(d)
        return np.clip(p.rect(x1, y1, x2, y2, r) - p.rect(x1 + width, y1 + width, x2 - width,
                                                          y2 - width, max(0.0, r - width)), 0, 1)

    bright = np.full(3, 248, np.float32)
    p.fill(ring(0, rim + wall + 1, 8), tint, 0.3)
    p.fill(ring(rim + wall, 7, 3), np.array([150, 152, 156], np.float32), 0.35)
    p.fill(ring(rim, wall / 2, 5), tint, 0.12)
    fx1, fy1, fx2, fy2 = inset(rim + wall)
    step = 40.0
    ribs = [((x, PAD + rim), (x, fy1)) for x in np.arange(fx1 + 20, fx2 - 14, step)]
    ribs += [((x, fy2), (x, PAD + bh - rim)) for x in np.arange(fx1 + 20, fx2 - 14, step)]
    ribs += [((PAD + rim, y), (fx1, y)) for y in np.arange(fy1 + 20, fy2 - 14, step)]
    ribs += [((fx2, y), (PAD + bw - rim, y)) for y in np.arange(fy1 + 20, fy2 - 14, step)]
    p.fill(p.lines(ribs, 1.6), bright, 0.14)
    cy = PAD + bh / 2
    clip = p.rect(PAD - 7, cy - 22, PAD + 2, cy + 22, 2)
    p.fill(clip, tint * 1.05, 0.55)
    p.fill(np.clip(clip - p.rect(PAD - 6, cy - 21, PAD + 1, cy + 21, 1), 0, 1), bright, 0.5)
    p.fill(ring(0, rim, 8), np.minimum(tint * 1.1, 255), 0.55)
    for d in (0.5, rim - 1.2):
        p.fill(ring(d, 1.2, 8 - d), bright, 0.6)
    p.fill(ring(rim, 1.2, 6), tint * 0.5, 0.3)
    sprite = p.sprite(0)
    if mirrored:
        return sprite.pm[:, ::-1].copy(), sprite.alpha[:, ::-1].copy()
    return sprite.pm, sprite.alpha


def bin_shadow(bins: list[Bin], h: int, w: int) -> np.ndarray:
    """How much light the bins leave on the carpet, [h, w] in 0..1 (soft, so drawn small)."""
    q = 4
    shadow = np.zeros((h // q, w // q), np.uint8)
    for b in bins:
        poly_mask(0, 0, [rounded_rect((b.x1 + 3) / q, (b.y1 + 5) / q, (b.x2 + 3) / q,
                                      (b.y2 + 5) / q, 2)], into=shadow)
    soft = cv2.GaussianBlur(shadow.astype(np.float32) / 255, (0, 0), 1.5)
    return 1 - 0.5 * cv2.resize(soft, (w, h))


def _draw_bins(rng: np.random.Generator, img: np.ndarray, bins: list[Bin]) -> None:
    h, w = img.shape[:2]
    for b in bins:
        pm, alpha = _bin_overlay(b.name[1] == "r")
        x0, y0 = int(b.x1) - PAD, int(b.y1) - PAD
        oh, ow = alpha.shape
        cx0, cy0 = max(0, -x0), max(0, -y0)
        cx1, cy1 = min(ow, w - x0), min(oh, h - y0)
        roi = img[y0 + cy0:y0 + cy1, x0 + cx0:x0 + cx1]
        roi *= 1 - alpha[cy0:cy1, cx0:cx1, None]
        roi += pm[cy0:cy1, cx0:cx1]
        fx1, fy1, fx2, fy2 = b.floor                     # white paper, nearly filling the floor
        px1, py1 = int(fx1 + rng.uniform(0, 5)), int(fy1 + rng.uniform(0, 5))
        px2, py2 = int(fx2 - rng.uniform(0, 5)), int(fy2 - rng.uniform(0, 5))
        img[py1:py2, px1:px2] = texture.paper(rng, py2 - py1, px2 - px1)


def _draw_marker_sheet(rng: np.random.Generator, img: np.ndarray, x1: float) -> None:
    """The calibration markers to the right of the bins in PFN-PIC photos."""
    w = img.shape[1]
    if x1 > w - 60:
        return
    y1 = rng.uniform(80, 180)
    x2, y2 = min(w + 20, x1 + rng.uniform(70, 100)), y1 + rng.uniform(180, 260)
    paint_rects(img, [(x1, y1, x2, y2)], np.array([226, 224, 218], np.float32))
    size = min(48.0, (x2 - x1) - 12)
    for k in range(int(rng.integers(1, 3))):
        mx, my = x1 + 6, y1 + 10 + k * (size + 30)
        if my + size > y2:
            break
        paint_rects(img, [(mx, my, mx + size, my + size)], np.full(3, 20.0))
        cell = size / 6
        bits = rng.random((4, 4)) < 0.5
        cells = [(mx + (c + 1) * cell, my + (r + 1) * cell, mx + (c + 2) * cell,
                  my + (r + 2) * cell) for r, c in zip(*np.nonzero(bits), strict=True)]
        if cells:
            paint_rects(img, cells, np.full(3, 230.0))


def _pick(rng: np.random.Generator, kinds: tuple[str, ...] = KINDS) -> tuple[str, str, str, str]:
    kind = str(rng.choice(kinds))
    spec = CATALOG[kind]
    colour = str(rng.choice(spec.colours))
    fancy = [p for p in spec.patterns if p != "plain"]
    pattern = str(rng.choice(fancy)) if fancy and rng.random() < 0.45 else "plain"
    size = str(rng.choice(SIZES, p=[0.3, 0.45, 0.25]))
    return kind, colour, pattern, size


def choose_objects(rng: np.random.Generator, places: tuple[str, ...], singles: int, groups: int,
                   kinds: tuple[str, ...] = KINDS) -> list[SceneObject]:
    """`groups` sets of look-alike twins (or triplets), then `singles` more, over `places`."""
    out: list[SceneObject] = []
    order = rng.permutation(len(places))
    for _ in range(groups):
        kind, colour, pattern, size = _pick(rng, kinds)
        first = places[order[len(out) % len(places)]]
        for c in range(3 if rng.random() < 0.2 else 2):
            place = first if c == 0 or rng.random() < 0.5 else str(rng.choice(places))
            out.append(SceneObject(kind, colour, pattern, size, place))
    for _ in range(singles):
        kind, colour, pattern, size = _pick(rng, kinds)
        out.append(SceneObject(kind, colour, pattern, size, places[order[len(out) % len(places)]]))
    return out


def render(rng: np.random.Generator) -> SynthScene:
    bins = _bins(rng)
    img = texture.carpet(rng, HEIGHT, WIDTH, bin_shadow(bins, HEIGHT, WIDTH))
    if rng.random() < 0.6:
        _draw_marker_sheet(rng, img, max(b.x2 for b in bins) + rng.uniform(8, 20))
    _draw_bins(rng, img, bins)
    stage = Stage(img)
    by_name = {b.name: b for b in bins}

    objects = choose_objects(rng, BOXES, int(rng.integers(12, 17)), int(rng.integers(2, 5)))
    special: list[tuple[SceneObject, str]] = []
    if rng.random() < P_IVI:
        kind, colour, pattern, _ = _pick(rng, THIN)
        special.append((SceneObject(kind, colour, pattern, "small", str(rng.choice(BOXES))),
                        "IVI"))
    if rng.random() < P_ER:
        kind, colour, pattern, size = _pick(rng, ELONGATED)
        special.append((SceneObject(kind, colour, pattern, "large" if size == "small" else size,
                                    str(rng.choice(BOXES))), "ER"))
    look: dict[tuple, Sprite] = {}        # look-alikes are the same product: one sprite each
    sprites = []
    for o in objects:
        key = (o.kind, o.colour, o.pattern, o.size)
        if key not in look:
            look[key] = object_sprite(rng, o.kind, o.colour, o.pattern, o.size, SCALE)
        sprites.append(look[key])
    sprites += [object_sprite(rng, o.kind, o.colour, o.pattern, o.size,
                              SCALE * (0.5 if why == "IVI" else 1.0)) for o, why in special]
    wants = [None] * len(objects) + [why for _, why in special]
    objects += [o for o, _ in special]
    order = sorted(range(len(objects)), key=lambda i: (wants[i] is not None, wants[i] == "ER",
                                                       -sprites[i].alpha.sum()))
    light = rng.uniform(np.pi / 6, np.pi / 3)
    placed: list[SceneObject] = []
    hints: list[tuple[int, int, int, int]] = []
    drawn: list[int] = []
    areas: list[int] = []
    for i in order:
        obj, sprite, want = objects[i], sprites[i], wants[i]
        p = _find_spot(rng, stage, sprite, by_name[obj.place], want, hints, areas)
        if p is None:
            continue
        stage.cast_shadow(p, np.cos(light) * (1 + 0.35 * p.lift), np.sin(light) *
                          (1 + 0.35 * p.lift), 1.2 + 0.12 * p.lift, 0.42)
        stage.draw(p, len(placed))
        placed.append(obj)
        hints.append(p.bounds())
        drawn.append(int(p.solid().sum()))
        areas.append(drawn[-1])
    objects = settle(stage, placed, hints, drawn)
    for obj in objects:
        obj.dest = str(rng.choice([b for b in BOXES if b != obj.place]))
    image = texture.camera(rng, stage.image, warmth=rng.uniform(0.02, 0.08),
                           noise=rng.uniform(1.2, 2.4))
    return SynthScene("tabletop", image, objects, BOXES, near=NEAR_SHARE * WIDTH)


def _find_spot(rng: np.random.Generator, stage: Stage, sprite, b: Bin, want: str | None,
               boxes: list[tuple[int, int, int, int]], areas: list[int]) -> Placement | None:
    """Somewhere in bin `b` where the object fits its role, or None after enough tries."""
    fx1, fy1, fx2, fy2 = b.floor
    slack = b.wall * 0.4
    best, best_score = None, 0.0
    tries = 40 if want == "ER" else 24
    # free floor, as distance to the nearest object: centres are drawn where the sprite's
    # short side fits, so crowded bins do not waste tries
    ox, oy = int(fx1 - slack), int(fy1 - slack)
    free = (stage.owner[oy:int(fy2 + slack), ox:int(fx2 + slack)] < 0).astype(np.uint8)
    dist = cv2.distanceTransform(free, cv2.DIST_L2, 3)
    probe = rng.integers(0, dist.size, 256)
    room = probe[dist.ravel()[probe] >= 0.45 * min(sprite.alpha.shape)]
    for _ in range(tries):
        if want == "ER":
            angle = rng.choice([1, -1]) * rng.uniform(32, 58) + rng.choice([0, 180])
        elif want == "IVI":
            angle = rng.choice([0, 90]) + rng.uniform(-3, 3)
        elif rng.random() < 0.6:
            angle = rng.choice([0, 90, 180, 270]) + rng.normal(0, 12)
        else:
            angle = rng.uniform(0, 360)
        bw, bh = stage.extent(sprite, angle)
        if bw > fx2 - fx1 + 2 * slack or bh > fy2 - fy1 + 2 * slack:
            continue
        if want != "ER" and len(room):
            y, x = divmod(int(room[int(rng.integers(len(room)))]), dist.shape[1])
            cx = float(np.clip(ox + x + 0.5, fx1 - slack + bw / 2, fx2 + slack - bw / 2))
            cy = float(np.clip(oy + y + 0.5, fy1 - slack + bh / 2, fy2 + slack - bh / 2))
        else:
            cx = rng.uniform(fx1 - slack + bw / 2, fx2 + slack - bw / 2)
            cy = rng.uniform(fy1 - slack + bh / 2, fy2 + slack - bh / 2)
        p = stage.place(sprite, cx, cy, angle)
        solid = p.solid()
        area = int(solid.sum())
        if area == 0:
            continue
        under = stage.owner[p.y0:p.y1, p.x0:p.x1][solid]
        under = under[under >= 0]
        limit = 0.2 if want == "ER" else 0.04
        if len(under) > limit * area:
            continue
        each = np.bincount(under, minlength=len(areas))
        if (each > (0.3 if want == "ER" else 0.04) * np.asarray(areas[:len(each)])).any():
            continue
        box = p.bounds()
        box_area = (box[2] - box[0]) * (box[3] - box[1])
        others = stage.others_in_box(box)
        if want == "ER":
            if others / box_area > best_score:
                best, best_score = p, others / box_area
            if best_score >= 0.35:                 # clearly over its neighbours: enough
                break
            continue
        if others > 0.1 * box_area or _intrudes(p, boxes):
            continue
        return p
    if want == "ER" and best_score >= 0.26:
        return best
    return None


def _intrudes(p: Placement, boxes: list[tuple[int, int, int, int]], share: float = 0.1) -> bool:
    """Would `p` fill more than `share` of some earlier object's box (making that one ER)?"""
    if not boxes:
        return False
    b = np.asarray(boxes)
    hit = (b[:, 0] < p.x1) & (b[:, 2] > p.x0) & (b[:, 1] < p.y1) & (b[:, 3] > p.y0)
    solid = p.solid()
    for x1, y1, x2, y2 in b[hit].tolist():
        ix1, iy1, ix2, iy2 = max(x1, p.x0), max(y1, p.y0), min(x2, p.x1), min(y2, p.y1)
        inside = solid[iy1 - p.y0:iy2 - p.y0, ix1 - p.x0:ix2 - p.x0].sum()
        if inside > share * (x2 - x1) * (y2 - y1):
            return True
    return False

