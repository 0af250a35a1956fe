"""Backgrounds and camera effects: carpet, paper, wall, wood, lighting and sensor noise.

Everything works on float32 RGB images in 0..255. Fine-grained noise comes from fixed tiles
(built once from a constant seed) cut at a random place per image: that is as good as fresh
noise for a picture and ten times cheaper, and stays reproducible from the scene's generator.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

TILE = 1024


@lru_cache(maxsize=4)
def _tile(channels: int, blur: float, seed: int) -> np.ndarray:
    noise = np.random.default_rng(seed).standard_normal((TILE, TILE, channels), np.float32)
    if blur:
        noise = cv2.GaussianBlur(noise, (0, 0), blur).reshape(TILE, TILE, channels)
        noise /= noise.std()
    return noise


def tile_noise(rng: np.random.Generator, h: int, w: int, channels: int = 1,
               blur: float = 0.0) -> np.ndarray:
    """[h, w, channels] unit noise, a random window of a fixed tile (h, w <= 1024)."""
    tile = _tile(channels, blur, 7 + channels + int(blur * 10))
    y, x = int(rng.integers(0, TILE - h + 1)), int(rng.integers(0, TILE - w + 1))
    out = tile[y:y + h, x:x + w]
    if rng.random() < 0.5:
        out = out[::-1]
    if rng.random() < 0.5:
        out = out[:, ::-1]
    return out


def smooth_noise(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    """Noise with features about `cell` pixels across, roughly zero mean and unit spread."""
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    small = rng.standard_normal((gh, gw), dtype=np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)


@lru_cache(maxsize=1)
def _carpet_tile() -> np.ndarray:
    rng = np.random.default_rng(31)
    return (_tile(1, 0.7, 1)[..., 0] * 9.0 + smooth_noise(rng, TILE, TILE, 40) * 3.0
            + smooth_noise(rng, TILE, TILE, 9) * 2.0)


def carpet(rng: np.random.Generator, h: int, w: int, light: np.ndarray | None = None
           ) -> np.ndarray:
    """A dark, fine-grained carpet with slow blotches, like the floor under the PFN-PIC bins;
    `light` [h, w] darkens it where shadows fall."""
    base = np.array([50, 46, 49], np.float32) * rng.uniform(0.8, 1.25)
    base += rng.uniform(-5, 5, size=3).astype(np.float32)
    y, x = int(rng.integers(0, TILE - h + 1)), int(rng.integers(0, TILE - w + 1))
    lum = _carpet_tile()[y:y + h, x:x + w]
    if rng.random() < 0.5:
        lum = lum[:, ::-1]
    out = base[None, None, :] + lum[..., None]
    if light is not None:
        out *= light[..., None]
    return out


def paper(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Slightly warm white paper with faint uneven lighting."""
    base = np.array([240, 238, 232], np.float32) + rng.uniform(-6, 3, size=3).astype(np.float32)
    lum = smooth_noise(rng, h, w, max(h, w) / 2) * 3.0
    return base[None, None, :] + lum[..., None]


def wall(rng: np.random.Generator, h: int, w: int, colour: np.ndarray) -> np.ndarray:
    """A painted wall, brighter at the top where the ceiling light is."""
    ramp = np.linspace(1.06, 0.86, h, dtype=np.float32)[:, None]
    lum = 1.0 + smooth_noise(rng, h, w, 60) * 0.012
    return colour[None, None, :] * (ramp * lum)[..., None]


def wood(rng: np.random.Generator, h: int, w: int, colour: np.ndarray, plank: int = 0
         ) -> np.ndarray:
    """Wood with streaky grain along x; planks (`plank` px tall) get their own shade."""
    streak = cv2.resize(rng.standard_normal((max(2, h // 2), max(2, w // 24)), dtype=np.float32),
                        (w, h), interpolation=cv2.INTER_LINEAR)
    lum = 1.0 + streak * 0.05
    if plank:
        shades = 1.0 + rng.uniform(-0.08, 0.08, size=h // plank + 1).astype(np.float32)
        lum = lum * shades[np.arange(h) // plank][:, None]
        lum[(np.arange(h) % plank) == 0] *= 0.7
    return colour[None, None, :] * lum[..., None]


@lru_cache(maxsize=4)
def _vignette(h: int, w: int) -> np.ndarray:
    yy, xx = np.ogrid[:h, :w]
    r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (h / 2)) ** 2
    return (1.0 - 0.12 * r2).astype(np.float32)[..., None]


def camera(rng: np.random.Generator, img: np.ndarray, warmth: float, noise: float) -> np.ndarray:
    """Lens softness, vignetting, white balance and sensor noise; returns uint8 RGB."""
    h, w = img.shape[:2]
    img = cv2.GaussianBlur(img, (3, 3), 0.6)
    gain = np.array([1.0 + 0.5 * warmth, 1.0, 1.0 - warmth], np.float32) * rng.uniform(0.95, 1.04)
    img *= _vignette(h, w)
    img *= gain
    img += tile_noise(rng, h, w, 3) * np.float32(noise)
    np.clip(img, 0, 255, out=img)
    return img.astype(np.uint8)
