"""Putting sprites into a scene: rotation, shadows, occlusion and the tight visible boxes.

`Stage.owner` records, per pixel, which object is on top (-1: none). Visible boxes come from
it, so a box is tight around what the camera sees, not around what was drawn underneath.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .sprites import Sprite

SOLID = 0.5          # alpha above which a pixel belongs to the object


@dataclass
class Placement:
    """A sprite turned and moved into scene coordinates, cropped to the image. Only the alpha
    is warped up front (enough to judge the spot); the colour is warped when drawn."""

    x0: int
    y0: int
    alpha: np.ndarray
    sprite: Sprite
    matrix: np.ndarray      # sprite -> placement-window coordinates, before cropping
    crop: tuple[int, int]   # how much of the window's top-left fell outside the image
    _solid: np.ndarray | None = None

    @property
    def lift(self) -> float:
        return self.sprite.lift

    def pm(self) -> np.ndarray:
        """The colour, premultiplied by alpha, in the same window as `alpha`."""
        cx0, cy0 = self.crop
        h, w = self.alpha.shape
        full = cv2.warpAffine(self.sprite.pm, self.matrix, (cx0 + w, cy0 + h), flags=cv2.INTER_LINEAR)
        return full[cy0:, cx0:]

    @property
    def x1(self) -> int:
        return self.x0 + self.alpha.shape[1]

    @property
    def y1(self) -> int:
        return self.y0 + self.alpha.shape[0]

    def solid(self) -> np.ndarray:
        if self._solid is None:
            self._solid = self.alpha > SOLID
        return self._solid

    def bounds(self) -> tuple[int, int, int, int]:
        """Tight (x1, y1, x2, y2) of the solid pixels, exclusive at the far end."""
        solid = self.solid()
        rows, cols = np.flatnonzero(solid.any(1)), np.flatnonzero(solid.any(0))
        if len(cols) == 0:
            return (self.x0, self.y0, self.x0, self.y0)
        return (self.x0 + int(cols[0]), self.y0 + int(rows[0]), self.x0 + int(cols[-1]) + 1,
                self.y0 + int(rows[-1]) + 1)


class Stage:
    def __init__(self, image: np.ndarray):
        self.image = image.astype(np.float32, copy=False)
        self.h, self.w = image.shape[:2]
        self.owner = np.full((self.h, self.w), -1, np.int16)

    @staticmethod
    def extent(sprite: Sprite, angle: float) -> tuple[int, int]:
        """Width and height of the window that holds the sprite turned by `angle` degrees."""
        h, w = sprite.alpha.shape
        c, s = abs(np.cos(np.radians(angle))), abs(np.sin(np.radians(angle)))
        return int(np.ceil(w * c + h * s)) + 2, int(np.ceil(w * s + h * c)) + 2

    def place(self, sprite: Sprite, cx: float, cy: float, angle: float = 0.0) -> Placement:
        """The sprite centred at (cx, cy), turned `angle` degrees counter-clockwise."""
        h, w = sprite.alpha.shape
        m = cv2.getRotationMatrix2D((w / 2, h / 2), angle, 1.0)
        bw, bh = self.extent(sprite, angle)
        x0, y0 = int(np.floor(cx - bw / 2)), int(np.floor(cy - bh / 2))
        m[0, 2] += cx - x0 - w / 2
        m[1, 2] += cy - y0 - h / 2
        alpha = cv2.warpAffine(sprite.alpha, m, (bw, bh), flags=cv2.INTER_LINEAR)
        cx0, cy0 = max(0, -x0), max(0, -y0)              # crop to the image
        cx1, cy1 = min(bw, self.w - x0), min(bh, self.h - y0)
        return Placement(x0 + cx0, y0 + cy0, alpha[cy0:cy1, cx0:cx1], sprite, m, (cx0, cy0))

    def others_in_box(self, box: tuple[int, int, int, int], me: int = -2) -> int:
        """Pixels inside `box` that belong to some object other than `me`."""
        x1, y1, x2, y2 = box
        roi = self.owner[y1:y2, x1:x2]
        return int(((roi >= 0) & (roi != me)).sum())

    def cast_shadow(self, p: Placement, dx: float, dy: float, blur: float,
                    strength: float) -> None:
        """A soft shadow of the sprite, offset away from the light, darkest where it touches."""
        pad = int(abs(dx) + abs(dy) + 3 * blur + 2)
        x0, y0 = max(0, p.x0 - pad), max(0, p.y0 - pad)
        x1, y1 = min(self.w, p.x1 + pad), min(self.h, p.y1 + pad)
        a = np.zeros((y1 - y0, x1 - x0), np.float32)
        a[p.y0 - y0:p.y1 - y0, p.x0 - x0:p.x1 - x0] = p.alpha
        far = np.zeros_like(a)
        sx, sy = int(round(dx)), int(round(dy))        # whole pixels: the blur hides the rest
        far[max(0, sy):a.shape[0] + min(0, sy), max(0, sx):a.shape[1] + min(0, sx)] = \
            a[max(0, -sy):a.shape[0] - max(0, sy), max(0, -sx):a.shape[1] - max(0, sx)]
        k = int(blur * 3) * 2 + 1
        shade = cv2.GaussianBlur(far + a * 0.5, (k, k), blur) * strength
        self.image[y0:y1, x0:x1] *= (1.0 - np.clip(shade, 0, 0.85))[..., None]

    def contact_shadow(self, x1: float, x2: float, y: float, strength: float) -> None:
        """The dark smudge under a thing standing on a surface (side view)."""
        cx, rx = (x1 + x2) / 2, (x2 - x1) * 0.6
        ry = max(2.0, rx * 0.12)
        bx0, by0 = max(0, int(cx - rx - 6)), max(0, int(y - ry - 6))
        bx1, by1 = min(self.w, int(cx + rx + 6)), min(self.h, int(y + ry + 6))
        if bx1 <= bx0 or by1 <= by0:
            return
        yy, xx = np.mgrid[by0:by1, bx0:bx1].astype(np.float32)
        d = ((xx - cx) / rx) ** 2 + ((yy - y) / ry) ** 2
        self.image[by0:by1, bx0:bx1] *= (1.0 - strength * np.exp(-d * 1.5))[..., None]

    def draw(self, p: Placement, index: int) -> None:
        roi = self.image[p.y0:p.y1, p.x0:p.x1]
        roi *= 1.0 - p.alpha[..., None]
        roi += p.pm()
        self.owner[p.y0:p.y1, p.x0:p.x1][p.solid()] = index

    def cover(self, mask: np.ndarray, colour: np.ndarray) -> None:
        """Paint something in front of the objects (a sink's front): it hides what it covers."""
        self.image *= 1.0 - mask[..., None]
        self.image += colour * mask[..., None]
        self.owner[mask > SOLID] = -1

    def visible_boxes(self, n: int, hint: list[tuple[int, int, int, int]]
                      ) -> list[tuple[tuple[int, int, int, int], int] | None]:
        """For objects 0..n-1: (tight visible box, visible pixels), or None if all hidden.
        `hint[i]` is a box known to hold all of object i, so only that part is searched."""
        out: list[tuple[tuple[int, int, int, int], int] | None] = []
        for i in range(n):
            x1, y1, x2, y2 = hint[i]
            ys, xs = np.nonzero(self.owner[y1:y2, x1:x2] == i)
            if len(xs) == 0:
                out.append(None)
                continue
            out.append(((x1 + int(xs.min()), y1 + int(ys.min()), x1 + int(xs.max()) + 1,
                         y1 + int(ys.max()) + 1), len(xs)))
        return out
