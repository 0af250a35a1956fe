"""Object sprites: each kind painted with OpenCV as colour + alpha, lit like a real thing.

A top view lies along x (long side = sprite width). The room's side view reuses it, stood up
for upright things (a bottle lying seen from above looks like a bottle standing seen from the
side). Shading is baked in: cylinders get a diffuse falloff and a specular stripe, spheres a
radial falloff and a highlight, flat things a bevel. Labels carry random brand-like text.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from .catalog import CATALOG, SIZE_SCALE, contrast_colour, jitter_colour
from .draw import SUB, poly_mask, rounded_rect

FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_TRIPLEX,
         cv2.FONT_HERSHEY_COMPLEX)
SILVER = np.array([196, 198, 202], np.float32)
WHITE = np.array([240, 240, 236], np.float32)
F = 1 << SUB
NOUNS = {noun for spec in CATALOG.values() for noun in spec.nouns} | {"bin", "box", "top", "cap"}


@dataclass
class Sprite:
    pm: np.ndarray          # [h, w, 3] float32 colour premultiplied by alpha, 0..255
    alpha: np.ndarray       # [h, w] float32, 0..1
    lift: float             # how far it stands off the ground in pixels (sets the shadow)


class Painter:
    """A small canvas for one object: shapes are masks, and paint lands where masks say.
    Colour is kept premultiplied by alpha, so translucent layers stack correctly."""

    def __init__(self, w: float, h: float):
        self.w, self.h = max(3, int(round(w))), max(3, int(round(h)))
        self.pm = np.zeros((self.h, self.w, 3), np.float32)
        self.alpha = np.zeros((self.h, self.w), np.float32)

    @cached_property
    def xx(self) -> np.ndarray:
        """Pixel-centre x of every pixel (and `yy`, y), for shading and patterns."""
        return np.broadcast_to(np.arange(self.w, dtype=np.float32) + 0.5, (self.h, self.w))

    @cached_property
    def yy(self) -> np.ndarray:
        return np.broadcast_to((np.arange(self.h, dtype=np.float32) + 0.5)[:, None],
                               (self.h, self.w))

    # shapes -> float masks in 0..1 ------------------------------------------------------------
    def poly(self, *polys) -> np.ndarray:
        return poly_mask(self.h, self.w, polys).astype(np.float32) / 255.0

    def rect(self, x1, y1, x2, y2, r: float = 0.0) -> np.ndarray:
        return self.poly(rounded_rect(x1, y1, x2, y2, r))

    def ellipse(self, cx, cy, rx, ry) -> np.ndarray:
        t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        return self.poly(np.stack([cx + rx * np.cos(t), cy + ry * np.sin(t)], 1))

    def lines(self, segments, width: float) -> np.ndarray:
        """Anti-aliased line segments ((x1, y1), (x2, y2)), all drawn in one call."""
        m = np.zeros((self.h, self.w), np.uint8)
        pts = np.round(np.asarray(list(segments), np.float64).reshape(-1, 2, 2) * F)
        if len(pts):
            cv2.polylines(m, list(pts.astype(np.int32)), False, 255, max(1, int(round(width))),
                          cv2.LINE_AA, SUB)
        return m.astype(np.float32) / 255.0

    def text(self, word: str, x1, y1, x2, y2, font: int, bold: int = 1) -> np.ndarray:
        """`word` fitted into the box (x1, y1, x2, y2), as a mask."""
        m = np.zeros((self.h, self.w), np.uint8)
        (tw, th), base = cv2.getTextSize(word, font, 1.0, bold)
        scale = min((x2 - x1) / max(tw, 1), (y2 - y1) / max(th + base, 1))
        if scale * th >= 3:
            (tw, th), base = cv2.getTextSize(word, font, scale, bold)
            org = (int(x1 + (x2 - x1 - tw) / 2), int(y1 + (y2 - y1 + th) / 2))
            cv2.putText(m, word, org, font, scale, 255, bold, cv2.LINE_AA)
        return m.astype(np.float32) / 255.0

    # paint ---------------------------------------------------------------------------------
    def fill(self, mask: np.ndarray, colour, opacity: float = 1.0) -> None:
        """Add material on top: colour where the mask is, and the mask to the alpha."""
        m = mask * np.float32(opacity)
        self.pm += (np.asarray(colour, np.float32) - self.pm) * m[..., None]
        self.alpha += (1.0 - self.alpha) * m

    def paint(self, mask: np.ndarray, colour, opacity: float = 1.0) -> None:
        """Print on the material already there (alpha unchanged)."""
        m = (mask * np.float32(opacity))[..., None]
        self.pm += (np.asarray(colour, np.float32) * self.alpha[..., None] - self.pm) * m

    def cut(self, mask: np.ndarray) -> None:
        """Remove material (a hole)."""
        self.pm *= (1.0 - mask)[..., None]
        self.alpha *= 1.0 - mask

    def shade(self, factor: np.ndarray) -> None:
        self.pm *= factor[..., None] if factor.ndim == 2 else factor

    def gloss(self, amount: np.ndarray) -> None:
        self.pm += (255.0 * self.alpha[..., None] - self.pm) * np.clip(amount, 0, 1)[..., None]

    def sprite(self, lift: float) -> Sprite:
        alpha = np.clip(self.alpha, 0, 1)
        return Sprite(np.clip(self.pm, 0, 255 * alpha[..., None]), alpha, float(lift))

    # lighting ------------------------------------------------------------------------------
    def cylinder(self, y0: float = 0.0, y1: float | None = None, shine: float = 0.45,
                 at: float = 0.3) -> None:
        """Shade as a cylinder lying along x between rows y0 and y1."""
        y1 = self.h if y1 is None else y1
        t = np.clip((self.yy[:, :1] - y0) / max(y1 - y0, 1), 0, 1)
        u = 2 * t - 1
        self.shade(np.broadcast_to(0.6 + 0.4 * np.sqrt(np.clip(1 - u * u, 0, 1)), self.alpha.shape))
        self.gloss(np.broadcast_to(shine * np.exp(-((t - at) / 0.07) ** 2), self.alpha.shape)
                   * (self.alpha > 0))

    def sphere(self, cx, cy, r, shine: float = 0.55) -> None:
        """Shade the disc of radius r around (cx, cy) as a ball lit from the upper left."""
        dx, dy = (self.xx - cx) / r, (self.yy - cy) / r
        d2 = dx * dx + dy * dy
        inside = np.clip((1.0 - d2) * r, 0, 1)
        lx, ly = dx + 0.38, dy + 0.38
        lit = 0.55 + 0.45 * np.sqrt(np.clip(1 - d2, 0, 1)) - 0.08 * (dx + dy)
        self.shade(1 + (lit - 1) * inside)
        self.gloss(shine * np.exp(-(lx * lx + ly * ly) / 0.035) * inside)

    def bevel(self, x1, y1, x2, y2, size: float = 3.0) -> None:
        """A flat top face: lit edges top-left, shadowed edges bottom-right."""
        dr = np.clip((x2 - self.xx) / size, 0, 1) * np.clip((y2 - self.yy) / size, 0, 1)
        dl = np.clip((self.xx - x1) / size, 0, 1) * np.clip((self.yy - y1) / size, 0, 1)
        self.shade(0.72 + 0.28 * dr)
        self.gloss(0.25 * (1 - dl) * dr)


def brand(rng: np.random.Generator, letters: tuple[int, int] = (3, 7)) -> str:
    """A made-up product name for labels; never an object noun, which would mislead a reader."""
    cons, vows = "BCDFGHKLMNPRSTVZ", "AEIOU"
    while True:
        n = int(rng.integers(*letters))
        word = "".join(rng.choice(list(cons if i % 2 == 0 else vows)) for i in range(n))
        if word.lower() not in NOUNS:
            return word if rng.random() < 0.6 else word.capitalize()


def pattern_fill(rng: np.random.Generator, p: Painter, colour: str, pattern: str,
                 base: np.ndarray | None = None) -> np.ndarray:
    """The object's surface colour field [h, w, 3]: its colour, with stripes, dots or checks."""
    base = jitter_colour(rng, colour) if base is None else base
    out = np.broadcast_to(base, (p.h, p.w, 3)).copy()
    if pattern == "plain":
        return out
    unit = max(4.0, min(p.w, p.h) * rng.uniform(0.2, 0.3))
    if pattern == "checked":
        mix = np.float32(255.0 if base.mean() < 140 else 0.0)
        second = base * 0.55 + mix * 0.45
        ox, oy = rng.uniform(0, unit, 2)
        cells = ((np.floor((p.xx + ox) / unit) + np.floor((p.yy + oy) / unit)) % 2)[..., None]
        return out * (1 - cells) + second * cells
    second = jitter_colour(rng, contrast_colour(rng, colour))
    if pattern == "striped":
        angle = rng.choice([0.0, np.pi / 2, np.pi / 4, -np.pi / 4])
        s = p.xx * np.cos(angle) + p.yy * np.sin(angle) + rng.uniform(0, unit)
        phase = (s / unit) % 1.0
        m = np.clip((0.32 - np.abs(phase - 0.5)) * unit, 0, 1)  # a stripe 36 % of the period
    else:  # dotted: a staggered grid of round dots
        sp = unit * 0.9
        row = np.floor(p.yy / sp)
        gx = (p.xx + (row % 2) * sp / 2) % sp - sp / 2
        gy = p.yy % sp - sp / 2
        m = np.clip(sp * 0.24 - np.sqrt(gx * gx + gy * gy) + 0.5, 0, 1)
    return out * (1 - m[..., None]) + second * m[..., None]


# --- one painter per kind, top view; L along x, W along y ------------------------------------

def _bottle(rng, colour, pattern, L, W):
    p = Painter(L, W)
    cy = W / 2
    xs = np.linspace(0.64 * L, 0.84 * L, 8)
    s = (xs - xs[0]) / (xs[-1] - xs[0])
    hw = W / 2 * (1 - 0.56 * s ** 1.4)
    shoulder = np.concatenate([np.stack([xs, cy - hw], 1), np.stack([xs[::-1], cy + hw[::-1]], 1)])
    body = np.maximum(p.rect(0, 0, 0.7 * L, W, 0.3 * W), p.poly(shoulder))
    body = np.maximum(body, p.rect(0.8 * L, cy - 0.22 * W, 0.9 * L, cy + 0.22 * W))
    col = jitter_colour(rng, colour)
    clear = rng.random() < 0.35                 # tinted see-through plastic
    p.fill(body, col, 0.8 if clear else 1.0)
    label = p.rect(0.16 * L, 0, 0.56 * L, W) * body
    if pattern == "plain":
        band = WHITE if rng.random() < 0.5 else col * 0.7
        p.paint(label, band)
        p.paint(p.text(brand(rng), 0.18 * L, 0.2 * W, 0.54 * L, 0.8 * W, rng.choice(FONTS), 2)
                * label, col if band is WHITE else WHITE)
    else:
        p.paint(label, pattern_fill(rng, p, colour, pattern, col))
    cap_col = jitter_colour(rng, str(rng.choice(["white", "blue", "red", "green", "black"])))
    cap = p.rect(0.88 * L, cy - 0.26 * W, L, cy + 0.26 * W, 0.08 * W)
    p.fill(cap, cap_col)
    ridges = [((x, cy - 0.25 * W), (x, cy + 0.25 * W)) for x in np.arange(0.9 * L, L - 1, 2.5)]
    p.paint(p.lines(ridges, 1) * cap, cap_col * 0.7, 0.6)
    p.cylinder()
    return p.sprite(W * 0.5)


def _can(rng, colour, pattern, L, W):
    p = Painter(L, W)
    body = p.rect(0, 0, L, W, 0.12 * W)
    col = jitter_colour(rng, colour)
    p.fill(body, pattern_fill(rng, p, colour, pattern, col))
    if pattern == "plain":
        ink = WHITE if col.mean() < 170 else jitter_colour(rng, contrast_colour(rng, colour))
        if rng.random() < 0.5:
            x = np.linspace(0.12 * L, 0.88 * L, 20)
            wave = np.stack([x, W * (0.5 + 0.18 * np.sin(x / L * 2 * np.pi * rng.uniform(1, 2)))],
                            1)
            p.paint(p.lines(zip(wave[:-1], wave[1:], strict=True), max(1.5, 0.1 * W)), ink)
        p.paint(p.text(brand(rng), 0.2 * L, 0.18 * W, 0.8 * L, 0.62 * W, rng.choice(FONTS), 1),
                ink)
    for x1, x2 in ((0, 0.07 * L), (0.93 * L, L)):
        p.paint(p.rect(x1, 0, x2, W), SILVER)
    p.paint(p.lines([((0.07 * L, 1), (0.07 * L, W - 1)), ((0.93 * L, 1), (0.93 * L, W - 1))], 1),
            SILVER * 0.55)
    p.cylinder(shine=0.55)
    return p.sprite(W * 0.5)


def _cup(rng, colour, pattern, L, W):
    col = jitter_colour(rng, colour)
    if pattern == "plain" and rng.random() < 0.6:        # standing: rim and inside seen from above
        handle = rng.random() < 0.6
        p = Painter(W * (1.3 if handle else 1.0), W)
        r, c = W / 2 - 0.5, W / 2
        if handle:
            ring = p.rect(W - 0.3 * r, c - 0.14 * W, 1.28 * W, c + 0.14 * W, 0.1 * W)
            p.fill(ring, col * 0.9)
            p.cut(p.rect(W + 0.02 * W, c - 0.06 * W, 1.2 * W, c + 0.06 * W))
        p.fill(p.ellipse(c, c, r, r), col)
        inner = p.ellipse(c, c, 0.84 * r, 0.84 * r)
        inside = col * 0.9 if rng.random() < 0.5 else WHITE * 0.92
        p.paint(inner, inside)
        d = np.sqrt((p.xx - c + 0.25 * r) ** 2 + (p.yy - c + 0.25 * r) ** 2) / r
        p.shade(1 - inner * np.clip(0.45 - 0.5 * d, 0, 0.45))   # the far inside wall is lit
        p.shade(1 - inner * 0.25 * np.clip(((p.xx - c) + (p.yy - c)) / r, 0, 1))
        p.gloss(0.45 * np.exp(-((d - 0.92) / 0.05) ** 2) * (p.alpha > 0))
        return p.sprite(W * 0.8)
    p = Painter(L * 1.05, W * 0.88)                      # lying on its side
    h = p.h
    body = p.poly([[0, 0.14 * h], [0.9 * p.w, 0], [0.9 * p.w, h], [0, 0.86 * h]])
    p.fill(np.maximum(body, p.rect(0, 0.14 * h, 0.08 * p.w, 0.86 * h, 0.1 * h)),
           pattern_fill(rng, p, colour, pattern, col))
    p.cylinder(shine=0.4)
    mouth = p.ellipse(0.9 * p.w, h / 2, 0.1 * p.w, h / 2 - 0.5)
    p.fill(mouth, col * 0.95)
    p.paint(p.ellipse(0.9 * p.w, h / 2, 0.085 * p.w, 0.44 * h), col * 0.45)
    return p.sprite(h * 0.5)


def _box(rng, colour, pattern, L, W):
    p = Painter(L, W)
    p.fill(p.rect(0, 0, L, W, 1.0), pattern_fill(rng, p, colour, pattern))
    style = rng.integers(3)
    font = rng.choice(FONTS)
    if style == 0:                                   # a printed band with the product name
        y1, y2 = sorted(rng.uniform(0.25, 0.75, 2) * W)
        y1, y2 = min(y1, 0.4 * W), max(y2, 0.62 * W)
        band_col = WHITE if colour != "white" else jitter_colour(rng, "red")
        p.paint(p.rect(0.05 * L, y1, 0.95 * L, y2), band_col)
        p.paint(p.text(brand(rng), 0.1 * L, y1 + 1, 0.9 * L, y2 - 1, font, 2),
                jitter_colour(rng, colour) if colour != "white" else WHITE)
    elif style == 1:                                 # a logo and small print
        r = 0.22 * W
        p.paint(p.ellipse(0.25 * L, W / 2, r, r), jitter_colour(rng, contrast_colour(rng, colour)))
        p.paint(p.text(brand(rng), 0.45 * L, 0.3 * W, 0.95 * L, 0.7 * W, font, 1),
                jitter_colour(rng, contrast_colour(rng, colour)))
    else:
        p.paint(p.text(brand(rng, (4, 9)), 0.08 * L, 0.2 * W, 0.92 * L, 0.8 * W, font, 2),
                jitter_colour(rng, contrast_colour(rng, colour)), 0.9)
    p.bevel(0, 0, L, W, size=max(2.0, 0.06 * W))
    return p.sprite(W * 0.35)


def _tube(rng, colour, pattern, L, W):
    p = Painter(L, W)
    cy = W / 2
    xs = np.linspace(0.08 * L, 0.86 * L, 12)
    hw = W / 2 * (1 - 0.3 * ((xs - xs[0]) / (xs[-1] - xs[0])) ** 2)
    outline = np.concatenate([np.stack([xs, cy - hw], 1), np.stack([xs[::-1], cy + hw[::-1]], 1)])
    col = jitter_colour(rng, colour)
    p.fill(p.poly(outline), pattern_fill(rng, p, colour, pattern, col))
    crimp = p.rect(0, 0, 0.09 * L, W, 0.5)
    p.fill(crimp, col * 0.9 if pattern == "plain" else WHITE * 0.9)
    p.paint(p.lines([((x, 1), (x, W - 1)) for x in np.arange(1.5, 0.09 * L, 2)], 1) * crimp,
            col * 0.6, 0.5)
    if pattern == "plain":
        lab = p.rect(0.2 * L, 0.22 * W, 0.72 * L, 0.78 * W, 0.1 * W)
        p.paint(lab, WHITE if rng.random() < 0.6 else col * 0.6)
        p.paint(p.text(brand(rng), 0.22 * L, 0.26 * W, 0.7 * L, 0.74 * W, rng.choice(FONTS), 1)
                * lab, jitter_colour(rng, contrast_colour(rng, colour)))
    cap = p.rect(0.85 * L, cy - 0.22 * W, L, cy + 0.22 * W, 0.05 * W)
    p.fill(cap, jitter_colour(rng, str(rng.choice(["white", "blue", "red", "black"]))))
    p.cylinder(shine=0.35)
    return p.sprite(W * 0.35)


def _bag(rng, colour, pattern, L, W):
    p = Painter(L, W)
    teeth = max(3, int(W / 5))
    ys = np.linspace(0.04 * W, 0.96 * W, 2 * teeth + 1)
    zig = np.where(np.arange(len(ys)) % 2 == 0, 0.0, 0.025 * L)
    top = np.stack([np.linspace(0.02 * L, 0.98 * L, 10),
                    0.04 * W + 0.05 * W * np.sin(np.linspace(0, np.pi, 10))], 1)
    right = np.stack([L - zig, ys], 1)
    bottom = np.stack([np.linspace(0.98 * L, 0.02 * L, 10),
                       0.96 * W - 0.05 * W * np.sin(np.linspace(0, np.pi, 10))], 1)
    left = np.stack([zig, ys[::-1]], 1)
    p.fill(p.poly(np.concatenate([top, right, bottom, left])),
           pattern_fill(rng, p, colour, pattern))
    for x1, x2 in ((0, 0.08 * L), (0.92 * L, L)):
        seal = p.rect(x1, 0, x2, W)
        p.paint(p.lines([((x, 0), (x, W)) for x in np.arange(x1 + 1, x2, 2)], 1) * seal,
                np.zeros(3), 0.25)
    logo = p.ellipse(L / 2, W / 2, 0.28 * L, 0.24 * W)
    p.paint(logo, WHITE if colour not in ("white", "yellow") else jitter_colour(rng, "red"))
    p.paint(p.text(brand(rng), 0.26 * L, 0.32 * W, 0.74 * L, 0.68 * W, rng.choice(FONTS), 2)
            * logo, jitter_colour(rng, colour) if colour != "white" else jitter_colour(rng, "blue"))
    puff = ((p.xx - L / 2) / (L / 2)) ** 2 + ((p.yy - W / 2) / (W / 2)) ** 2
    p.shade(1.08 - 0.3 * np.clip(puff, 0, 1))
    folds = [((rng.uniform(0.1, 0.9) * L, rng.uniform(0, 1) * W),
              (rng.uniform(0.1, 0.9) * L, rng.uniform(0, 1) * W)) for _ in range(7)]
    p.gloss(p.lines(folds, 1) * 0.3 * p.alpha)
    return p.sprite(W * 0.25)


def _doll(rng, colour, pattern, L, W):
    p = Painter(L, W)
    col = jitter_colour(rng, colour)
    fur = col[None, None, :] * (1 + 0.035 * rng.standard_normal((p.h, p.w, 1), dtype=np.float32))
    head_r = min(0.19 * L, 0.36 * W)
    hx, cy = head_r + 1, W / 2
    parts = [p.ellipse(0.52 * L, 0.17 * W, 0.12 * L, 0.14 * W),      # arms
             p.ellipse(0.52 * L, 0.83 * W, 0.12 * L, 0.14 * W),
             p.ellipse(0.86 * L, 0.3 * W, 0.13 * L, 0.16 * W),        # legs
             p.ellipse(0.86 * L, 0.7 * W, 0.13 * L, 0.16 * W)]
    for part in parts:
        p.fill(part, fur * 0.92)
    body = p.ellipse(0.6 * L, cy, 0.24 * L, 0.3 * W)
    p.fill(body, pattern_fill(rng, p, colour, pattern, col) if pattern != "plain" else fur)
    for ey in (cy - 0.75 * head_r, cy + 0.75 * head_r):
        p.fill(p.ellipse(hx - 0.55 * head_r, ey, 0.35 * head_r, 0.35 * head_r), fur * 0.85)
    p.fill(p.ellipse(hx, cy, head_r, head_r), fur)
    p.sphere(hx, cy, head_r, 0.25)
    p.paint(p.ellipse(hx + 0.35 * head_r, cy, 0.38 * head_r, 0.42 * head_r), col * 0.6 + 95)
    for ey in (cy - 0.4 * head_r, cy + 0.4 * head_r):
        p.paint(p.ellipse(hx - 0.1 * head_r, ey, 0.11 * head_r + 0.5, 0.11 * head_r + 0.5),
                np.full(3, 20, np.float32))
    p.paint(p.ellipse(hx + 0.5 * head_r, cy, 0.1 * head_r + 0.5, 0.14 * head_r + 0.5),
            np.full(3, 30, np.float32))
    return p.sprite(W * 0.35)


def _ball(rng, colour, pattern, L, W):
    p = Painter(W, W)
    r = W / 2 - 0.5
    p.fill(p.ellipse(W / 2, W / 2, r, r), pattern_fill(rng, p, colour, pattern))
    p.sphere(W / 2, W / 2, r)
    return p.sprite(W * 0.5)


def _package(rng, colour, pattern, L, W):
    p = Painter(L, W)
    p.fill(p.rect(0, 0, L, W, 1.0), pattern_fill(rng, p, colour, pattern))
    p.paint(p.rect(0, 0, L, 0.2 * W), WHITE if colour != "white" else jitter_colour(rng, "blue"))
    p.paint(p.text(brand(rng), 0.05 * L, 0.02 * W, 0.6 * L, 0.18 * W, rng.choice(FONTS), 1),
            jitter_colour(rng, colour) if colour != "white" else WHITE)
    x1, y1, x2, y2 = 0.1 * L, 0.3 * W, 0.9 * L, 0.88 * W
    item_col = jitter_colour(rng, str(rng.choice(["white", "blue", "green", "yellow", "red"])))
    n = int(rng.integers(2, 5))
    step = (x2 - x1) / n
    for i in range(n):
        p.paint(p.rect(x1 + i * step + 0.12 * step, y1 + 0.08 * W, x1 + (i + 0.88) * step,
                       y2 - 0.08 * W, 0.15 * step), item_col)
    blister = p.rect(x1, y1, x2, y2, 0.12 * W)
    p.gloss(blister * 0.22)
    edge = p.rect(x1, y1, x2, y2, 0.12 * W) - p.rect(x1 + 1.5, y1 + 1.5, x2 - 1.5, y2 - 1.5,
                                                     0.12 * W)
    p.gloss(np.clip(edge, 0, 1) * 0.6)
    p.gloss(p.lines([((x1 + 0.2 * step, y2 - 2), (x1 + 0.8 * step + 4, y1 + 2))], 2) * 0.35)
    p.bevel(0, 0, L, W, 2.0)
    return p.sprite(W * 0.2)


def _jar(rng, colour, pattern, L, W):
    p = Painter(W, W)
    c, r = W / 2, W / 2 - 0.5
    col = jitter_colour(rng, colour)
    p.fill(p.ellipse(c, c, r, r), col)
    t = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    ridges = [((c + 0.88 * r * np.cos(a), c + 0.88 * r * np.sin(a)),
               (c + r * np.cos(a), c + r * np.sin(a))) for a in t]
    p.paint(p.lines(ridges, 1), col * 0.55 + 10, 0.6)
    p.paint(p.ellipse(c, c, 0.8 * r, 0.8 * r), col * 1.05 + 8)
    if rng.random() < 0.5:
        p.paint(p.text(brand(rng, (3, 5)), c - 0.5 * r, c - 0.25 * r, c + 0.5 * r, c + 0.25 * r,
                       rng.choice(FONTS), 1), WHITE if col.mean() < 150 else col * 0.4, 0.8)
    p.sphere(c, c, r * 1.6, 0.35)
    return p.sprite(W * 0.75)


def _sponge(rng, colour, pattern, L, W):
    p = Painter(L, W)
    col = jitter_colour(rng, colour)
    p.fill(p.rect(0, 0, L, W, 0.18 * W), col)
    if rng.random() < 0.5:                              # the scouring layer, seen on its edge
        p.paint(p.rect(0, 0, L, 0.22 * W, 0.18 * W), jitter_colour(rng, "green") * 0.6)
    n = int(L * W / 12)
    xs, ys = rng.uniform(0, L, n), rng.uniform(0, W, n)
    pores = p.lines([((x, y), (x + 0.6, y + 0.6)) for x, y in zip(xs, ys, strict=True)], 1)
    p.paint(pores, col * 0.55, 0.5)
    p.bevel(0, 0, L, W, 0.2 * W)
    return p.sprite(W * 0.4)


def _brush(rng, colour, pattern, L, W):
    p = Painter(L, W)
    cy = W / 2
    col = jitter_colour(rng, colour)
    xs = np.linspace(0.26 * L, L - 0.5, 10)
    hw = W / 2 * (0.45 + 0.35 * (xs - xs[0]) / (xs[-1] - xs[0]))
    handle = p.poly(np.concatenate([np.stack([xs, cy - hw], 1),
                                    np.stack([xs[::-1], cy + hw[::-1]], 1)]))
    head = p.rect(0, cy - 0.42 * W, 0.27 * L, cy + 0.42 * W, 0.2 * W)
    p.fill(np.maximum(handle, head), pattern_fill(rng, p, colour, pattern, col))
    bristles = p.rect(0.02 * L, cy - 0.36 * W, 0.22 * L, cy + 0.36 * W, 0.1 * W)
    tuft = WHITE if rng.random() < 0.6 else jitter_colour(rng, "blue")
    p.paint(bristles, tuft)
    p.paint(p.lines([((x, cy - 0.3 * W), (x, cy + 0.3 * W)) for x in np.arange(0.04 * L, 0.21 * L,
                                                                          2)], 1) * bristles,
            tuft * 0.7, 0.5)
    p.paint(p.ellipse(0.62 * L, cy, 0.1 * L, 0.28 * W) * handle,
            jitter_colour(rng, contrast_colour(rng, colour)))
    p.cylinder(shine=0.5)
    return p.sprite(W * 0.8)


def _pen(rng, colour, pattern, L, W):
    p = Painter(L, W)
    cy = W / 2
    col = jitter_colour(rng, colour)
    p.fill(p.poly([[0, cy], [0.08 * L, cy - 0.3 * W], [0.08 * L, cy + 0.3 * W]]), SILVER * 0.8)
    p.fill(p.rect(0.07 * L, 0, 0.76 * L, W, 0.3 * W), pattern_fill(rng, p, colour, pattern, col))
    p.fill(p.rect(0.72 * L, 0, L, W, 0.4 * W), col * 0.85)
    p.paint(p.lines([((0.78 * L, 0.2 * W), (0.97 * L, 0.2 * W))], max(1, 0.2 * W)), SILVER)
    p.cylinder(shine=0.5)
    return p.sprite(W * 0.5)


def _apple(rng, colour, pattern, L, W):
    p = Painter(W, W)
    c, r = W / 2, W / 2 - 1
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    rr = r * (1 - 0.04 * (1 + np.sin(2 * t + rng.uniform(0, 6))) - 0.02 * (1 + np.sin(3 * t)))
    col = jitter_colour(rng, colour)
    tint = np.array([230, 190, 60] if colour == "red" else [200, 40, 30], np.float32)
    side = np.clip((p.xx - c + (p.yy - c)) / (2 * r) + 0.5, 0, 1)[..., None] * 0.35
    p.fill(p.poly(np.stack([c + rr * np.cos(t), c + rr * np.sin(t)], 1)),
           col * (1 - side) + tint * side)
    n = int(W * 2)
    dots = p.lines([((x, y), (x + 0.5, y)) for x, y in rng.uniform(2, W - 2, (n, 2))], 1)
    p.paint(dots, col * 0.6 + 100, 0.35)
    p.sphere(c, c, r, 0.5)
    p.shade(1 - 0.35 * np.exp(-((p.xx - c) ** 2 + (p.yy - c) ** 2) / (0.03 * W * W)))
    a = rng.uniform(0, 2 * np.pi)
    p.paint(p.lines([((c, c), (c + 0.22 * r * np.cos(a), c + 0.22 * r * np.sin(a)))],
                    max(1.5, 0.06 * W)), np.array([90, 60, 30], np.float32))
    return p.sprite(W * 0.5)


def _banana(rng, colour, pattern, L, W):
    p = Painter(L, W)
    s = np.linspace(0, 1, 24)
    yc = W * (0.72 - 0.44 * 4 * s * (1 - s))
    th = W * 0.5 * (0.35 + 0.65 * np.sin(np.pi * s) ** 0.6)
    xs = 0.03 * L + s * 0.94 * L
    outline = np.concatenate([np.stack([xs, yc - th / 2], 1),
                              np.stack([xs[::-1], (yc + th / 2)[::-1]], 1)])
    col = jitter_colour(rng, colour)
    p.fill(p.poly(outline), col)
    ridge = p.lines(zip(np.stack([xs, yc - th * 0.1], 1)[2:-3],
                        np.stack([xs, yc - th * 0.1], 1)[3:-2], strict=True), max(1, 0.05 * W))
    p.gloss(ridge * 0.25)
    lower = p.lines(zip(np.stack([xs, yc + th * 0.3], 1)[1:-2],
                        np.stack([xs, yc + th * 0.3], 1)[2:-1], strict=True), max(1, 0.12 * W))
    p.paint(lower, col * 0.7, 0.6)
    tip = np.array([70, 50, 25], np.float32)
    p.fill(p.ellipse(xs[0] + 1, yc[0], 0.03 * L, th[0] * 0.6 + 1), tip)
    p.fill(p.ellipse(xs[-1] - 1, yc[-1], 0.025 * L, th[-1] * 0.5 + 1), tip)
    return p.sprite(W * 0.4)


def _tape(rng, colour, pattern, L, W):
    p = Painter(W, W)
    c, r = W / 2, W / 2 - 0.5
    col = jitter_colour(rng, colour)
    p.fill(p.ellipse(c, c, r, r), pattern_fill(rng, p, colour, pattern, col))
    d = np.sqrt((p.xx - c) ** 2 + (p.yy - c) ** 2) / r
    p.shade(0.93 + 0.07 * np.cos(d * 60))                   # the wound layers
    p.paint(p.ellipse(c, c, 0.7 * r, 0.7 * r), np.array([176, 142, 100], np.float32))
    p.cut(p.ellipse(c, c, 0.6 * r, 0.6 * r))               # the hole shows the paper below
    p.gloss(0.4 * np.exp(-((d - 0.85) / 0.06) ** 2) * np.clip(-(p.xx + p.yy - 2 * c) / r, 0, 1))
    return p.sprite(W * 0.3)


def _book(rng, colour, pattern, L, W):
    p = Painter(L, W)
    pages = np.array([232, 226, 208], np.float32)
    p.fill(p.rect(0, 0, L, W, 1.0), pages)
    p.paint(p.lines([((0, y), (L, y)) for y in (W - 1.5, 1.0)], 1), pages * 0.8)
    col = jitter_colour(rng, colour)
    cover = p.rect(0, 0, L - 2, W - 2, 1.0)
    p.paint(cover, pattern_fill(rng, p, colour, pattern, col))
    p.paint(p.rect(0, 0, 0.09 * L, W - 2), col * 0.7)
    tx1, ty1, tx2, ty2 = 0.22 * L, 0.2 * W, 0.9 * L, 0.45 * W
    title = p.rect(tx1, ty1, tx2, ty2, 1.0)
    p.paint(title, WHITE * 0.95 if col.mean() < 170 else col * 0.5)
    p.paint(p.text(brand(rng, (4, 8)), tx1 + 2, ty1 + 1, tx2 - 2, ty2 - 1, rng.choice(FONTS), 1),
            col if col.mean() < 170 else WHITE)
    p.bevel(0, 0, L, W, 2.0)
    return p.sprite(W * 0.2)


def _cloth(rng, colour, pattern, L, W):
    p = Painter(L, W)
    n = 10
    wob = lambda k: rng.uniform(-0.02, 0.02, k) * W   # noqa: E731
    xs = np.linspace(1, L - 1, n)
    ys = np.linspace(1, W - 1, n)
    outline = np.concatenate([np.stack([xs, 1 + np.abs(wob(n))], 1),
                              np.stack([L - 1 - np.abs(wob(n)), ys], 1),
                              np.stack([xs[::-1], W - 1 - np.abs(wob(n))], 1),
                              np.stack([1 + np.abs(wob(n)), ys[::-1]], 1)])
    p.fill(p.poly(outline), pattern_fill(rng, p, colour, pattern))
    p.shade(1 + 0.07 * rng.standard_normal((p.h, p.w), dtype=np.float32))     # terry loops
    for x in rng.uniform(0.3, 0.7, int(rng.integers(1, 3))) * L:
        p.shade(1 - 0.18 * np.exp(-((p.xx - x) / (0.04 * L)) ** 2))
    for x1 in (0.04 * L, 0.9 * L):
        p.gloss(p.rect(x1, 0, x1 + 0.05 * L, W) * 0.2)
    p.bevel(0, 0, L, W, 4.0)
    return p.sprite(W * 0.15)


def _car(rng, colour, pattern, L, W):
    p = Painter(L, W)
    tyre = np.full(3, 28, np.float32)
    for x in (0.2 * L, 0.78 * L):
        p.fill(p.rect(x - 0.09 * L, 0, x + 0.09 * L, W, 0.05 * W), tyre)
    col = jitter_colour(rng, colour)
    body = p.rect(0, 0.1 * W, L, 0.9 * W, 0.25 * W)
    p.fill(body, col)
    if pattern == "striped":
        stripe = jitter_colour(rng, contrast_colour(rng, colour))
        for y in (0.4 * W, 0.6 * W):
            p.paint(p.rect(0, y - 0.06 * W, L, y + 0.06 * W), stripe)
    glass = np.array([40, 52, 66], np.float32)
    p.paint(p.poly([[0.56 * L, 0.2 * W], [0.7 * L, 0.14 * W], [0.7 * L, 0.86 * W],
                    [0.56 * L, 0.8 * W]]), glass)
    p.paint(p.rect(0.22 * L, 0.22 * W, 0.32 * L, 0.78 * W, 0.08 * W), glass)
    for y in (0.22 * W, 0.78 * W):
        p.paint(p.ellipse(0.97 * L, y, 0.025 * L + 0.5, 0.07 * W + 0.5),
                np.array([250, 240, 180], np.float32))
    p.bevel(0, 0.1 * W, L, 0.9 * W, 0.15 * W)
    p.gloss(p.rect(0.34 * L, 0.3 * W, 0.54 * L, 0.7 * W, 0.1 * W) * 0.12)
    return p.sprite(W * 0.5)


def _battery(rng, colour, pattern, L, W):
    p = Painter(L, W)
    col = jitter_colour(rng, colour)
    p.fill(p.rect(0.94 * L, 0.32 * W, L, 0.68 * W), SILVER)
    p.fill(p.rect(0, 0, 0.95 * L, W, 0.15 * W), col)
    band = np.array([200, 150, 60], np.float32) if rng.random() < 0.6 else WHITE
    p.paint(p.rect(0.66 * L, 0, 0.95 * L, W), band)
    if pattern == "striped":
        p.paint(p.rect(0.3 * L, 0, 0.42 * L, W), jitter_colour(rng, contrast_colour(rng,
                                                                                    colour)))
    p.paint(p.rect(0, 0, 0.03 * L, W), SILVER * 0.9)
    p.cylinder(shine=0.6)
    return p.sprite(W * 0.5)


# --- side views that differ from a turned top view (the room); the bottom rests on y = h ----

def _cup_side(rng, colour, pattern, L, W):
    h, w = W * 1.05, W * 1.25
    p = Painter(w, h)
    bw = W * 0.95
    col = jitter_colour(rng, colour)
    ring = p.ellipse(bw + 0.12 * W, h * 0.5, 0.2 * W, 0.26 * h)
    p.fill(ring * (1 - p.ellipse(bw + 0.12 * W, h * 0.5, 0.1 * W, 0.15 * h)), col * 0.9)
    body = p.poly([[0, 0.08 * h], [bw, 0.08 * h], [bw * 0.94, h], [bw * 0.06, h]])
    p.fill(body, pattern_fill(rng, p, colour, pattern, col))
    p.fill(p.ellipse(bw / 2, 0.08 * h, bw / 2, 0.08 * h), col * 0.8)
    p.paint(p.ellipse(bw / 2, 0.08 * h, bw / 2 - 1.5, 0.06 * h), col * 0.4)
    _shade_columns(p, 0, bw)
    return p.sprite(0)


def _jar_side(rng, colour, pattern, L, W):
    h, w = W * 1.1, W
    p = Painter(w, h)
    col = jitter_colour(rng, colour)
    p.fill(p.rect(0, 0.18 * h, w, h, 0.12 * w), col)
    p.paint(p.rect(0, 0.4 * h, w, 0.78 * h), WHITE)
    p.paint(p.text(brand(rng, (3, 6)), 0.12 * w, 0.44 * h, 0.88 * w, 0.74 * h, rng.choice(FONTS),
                   1), col * 0.8)
    lid = p.rect(0.04 * w, 0, 0.96 * w, 0.2 * h, 0.04 * w)
    p.fill(lid, col * 0.75)
    p.paint(p.lines([((x, 1), (x, 0.19 * h)) for x in np.arange(0.08 * w, 0.95 * w, 2.5)], 1)
            * lid, col * 0.5, 0.5)
    _shade_columns(p, 0, w)
    return p.sprite(0)


def _car_side(rng, colour, pattern, L, W):
    h = L * 0.5
    p = Painter(L, h)
    col = jitter_colour(rng, colour)
    body = np.maximum(p.rect(0, 0.35 * h, L, 0.82 * h, 0.12 * h),
                      p.poly([[0.22 * L, 0.38 * h], [0.34 * L, 0.06 * h], [0.7 * L, 0.06 * h],
                              [0.84 * L, 0.38 * h]]))
    p.fill(body, col)
    if pattern == "striped":
        p.paint(p.rect(0, 0.5 * h, L, 0.6 * h) * body, jitter_colour(rng, contrast_colour(
            rng, colour)))
    glass = np.array([48, 60, 76], np.float32)
    p.paint(p.poly([[0.27 * L, 0.38 * h], [0.36 * L, 0.13 * h], [0.5 * L, 0.13 * h],
                    [0.5 * L, 0.38 * h]]), glass)
    p.paint(p.poly([[0.53 * L, 0.38 * h], [0.53 * L, 0.13 * h], [0.68 * L, 0.13 * h],
                    [0.78 * L, 0.38 * h]]), glass)
    for x in (0.22 * L, 0.78 * L):
        p.fill(p.ellipse(x, 0.8 * h, 0.12 * L, 0.2 * h - 0.5), np.full(3, 26, np.float32))
        p.fill(p.ellipse(x, 0.8 * h, 0.05 * L, 0.08 * h), SILVER)
    p.gloss(p.rect(0.02 * L, 0.4 * h, 0.98 * L, 0.46 * h) * body * 0.3)
    return p.sprite(0)


def _shade_columns(p: Painter, x0: float, x1: float) -> None:
    """Round shading across x for an upright cylinder between columns x0 and x1."""
    t = np.clip((p.xx[:1] - x0) / max(x1 - x0, 1), 0, 1)
    u = 2 * t - 1
    p.shade(np.broadcast_to(0.62 + 0.38 * np.sqrt(np.clip(1 - u * u, 0, 1)), p.alpha.shape))
    p.gloss(np.broadcast_to(0.35 * np.exp(-((t - 0.3) / 0.08) ** 2), p.alpha.shape)
            * (p.alpha > 0))


TOP: dict[str, Callable[..., Sprite]] = {
    "bottle": _bottle, "can": _can, "cup": _cup, "box": _box, "tube": _tube, "bag": _bag,
    "doll": _doll, "ball": _ball, "package": _package, "jar": _jar, "sponge": _sponge,
    "brush": _brush, "pen": _pen, "apple": _apple, "banana": _banana, "tape": _tape,
    "book": _book, "cloth": _cloth, "car": _car, "battery": _battery,
}
SIDE: dict[str, Callable[..., Sprite]] = {"cup": _cup_side, "jar": _jar_side, "car": _car_side}
assert set(TOP) == set(CATALOG)

# In the side view, things that stand up: their top view turned a quarter (k = 1 turns the
# right-hand end, where bottles have their cap, to the top; dolls have their head on the left).
# Flat things are shown squashed, as a low camera sees them; the rest lie as seen from above.
UPRIGHT = {"bottle": 1, "can": 1, "box": 1, "bag": 1, "doll": -1, "package": 1, "book": 1}
FLAT = {"cloth", "sponge"}


def object_sprite(rng: np.random.Generator, kind: str, colour: str, pattern: str, size: str,
                  scale: float = 1.0, view: str = "top") -> Sprite:
    """Paint one object. `scale` multiplies the kind's size (the room is drawn smaller)."""
    spec = CATALOG[kind]
    k = SIZE_SCALE[size] * scale * rng.uniform(0.93, 1.07)
    length = max(4.0, spec.length * k)
    width = max(3.0, spec.width * k * rng.uniform(0.92, 1.08))
    if view == "side" and kind in SIDE:
        return SIDE[kind](rng, colour, pattern, length, width)
    sprite = TOP[kind](rng, colour, pattern, length, width)
    if view == "side":
        if kind in UPRIGHT:
            turn = UPRIGHT[kind]
            sprite = Sprite(np.rot90(sprite.pm, turn).copy(), np.rot90(sprite.alpha, turn).copy(),
                            0.0)
        elif kind in FLAT:
            h, w = sprite.alpha.shape
            nh = max(3, int(h * 0.55))
            sprite = Sprite(cv2.resize(sprite.pm, (w, nh), interpolation=cv2.INTER_AREA),
                            cv2.resize(sprite.alpha, (w, nh), interpolation=cv2.INTER_AREA), 0.0)
    return sprite
