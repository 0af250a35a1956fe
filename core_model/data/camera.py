"""Camera and lighting the generator never renders: exposure, white balance, a light falling
off across the table, a slight change of viewpoint, defocus, sensor noise and JPEG.

The generated scenes all come out of one renderer with one camera, so a region encoder can
learn its exact pixels; a real robot's camera differs in every one of these. `camera_variant`
redraws an image (and its boxes, which a viewpoint change moves) with settings drawn from a
`CameraSettings`, for `tdu data perturb --kind camera` (core_model/data/perturb.py) and for
measuring how much of the encoder's kind and colour accuracy survives
(scripts/probe_region_encoder.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class CameraSettings:
    """Ranges each variant draws from uniformly; 0 (or a range of one value) switches one off."""

    exposure: tuple[float, float] = (0.55, 1.6)   # gain on linear intensity
    gamma: tuple[float, float] = (0.7, 1.45)
    white_balance: float = 0.18    # each channel's gain within 1 +- this
    light_falloff: float = 0.45    # a linear gradient across the image, this much darker at one
    #                                side (in a random direction) than at the other
    viewpoint: float = 0.04        # each corner moves by up to this fraction of the side
    blur: tuple[float, float] = (0.0, 1.8)        # Gaussian sigma in pixels
    noise: tuple[float, float] = (0.0, 10.0)      # sensor noise std in 8-bit levels
    jpeg_quality: tuple[int, int] = (30, 90)

    def __post_init__(self) -> None:
        for name in ("exposure", "gamma", "blur", "noise", "jpeg_quality"):
            low, high = getattr(self, name)
            if low > high:
                raise ValueError(f"{name}: low {low} above high {high}")
        if not 0 <= self.viewpoint < 0.25:
            raise ValueError(f"viewpoint must be in [0, 0.25), not {self.viewpoint}")
        if not 1 <= self.jpeg_quality[0] <= self.jpeg_quality[1] <= 100:
            raise ValueError(f"JPEG quality must be within 1..100, not {self.jpeg_quality}")
        if self.exposure[0] <= 0 or self.gamma[0] <= 0:
            raise ValueError("exposure and gamma must be positive")


DEFAULT_CAMERA = CameraSettings()


def camera_variant(image: np.ndarray, boxes: np.ndarray, rng: np.random.Generator,
                   settings: CameraSettings = DEFAULT_CAMERA) -> tuple[np.ndarray, np.ndarray]:
    """[H, W, 3] uint8 RGB and [N, 4] x1y1x2y2 boxes -> the same scene through another camera:
    the new image (same size) and each box's new bounds (the box of its moved corners, clipped
    to the image). Draws from `rng` in a fixed order, so a seed gives the same variant."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an [H, W, 3] uint8 image, not {image.shape} {image.dtype}")
    h, w = image.shape[:2]
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)

    def uniform(pair: tuple[float, float]) -> float:
        return float(rng.uniform(pair[0], pair[1]))

    corners = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    moved = corners + rng.uniform(-1, 1, (4, 2)).astype(np.float32) * settings.viewpoint \
        * np.float32([w, h])
    warp = cv2.getPerspectiveTransform(corners, moved)
    out = cv2.warpPerspective(image, warp, (w, h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REFLECT_101)
    boxes = warped_boxes(boxes, warp, w, h)

    x = out.astype(np.float32) / 255.0
    angle = rng.uniform(0, 2 * np.pi)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    along = ((xx / w - 0.5) * np.cos(angle) + (yy / h - 0.5) * np.sin(angle)) * np.sqrt(2)
    x *= (1.0 - settings.light_falloff * (along + 1) / 2)[..., None]   # 1 at one side
    x *= uniform(settings.exposure) * (1 + rng.uniform(-1, 1, 3) * settings.white_balance)
    x = np.clip(x, 0, 1) ** uniform(settings.gamma)
    sigma = uniform(settings.blur)
    if sigma > 0.05:
        x = cv2.GaussianBlur(x, (0, 0), sigma)
    x = x * 255.0 + rng.normal(0, uniform(settings.noise), x.shape)
    out = np.clip(x + 0.5, 0, 255).astype(np.uint8)
    quality = int(rng.integers(settings.jpeg_quality[0], settings.jpeg_quality[1] + 1))
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV could not JPEG-encode the image")
    return cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB), boxes


def warped_boxes(boxes: np.ndarray, warp: np.ndarray, width: int, height: int) -> np.ndarray:
    """The axis-aligned bounds of each box's four corners under `warp`, clipped to the image."""
    if len(boxes) == 0:
        return boxes.reshape(0, 4)
    x1, y1, x2, y2 = boxes.T
    corners = np.stack([np.stack([x1, y1], 1), np.stack([x2, y1], 1),
                        np.stack([x2, y2], 1), np.stack([x1, y2], 1)], 1)   # [N, 4, 2]
    moved = cv2.perspectiveTransform(corners.reshape(-1, 1, 2).astype(np.float64), warp)
    moved = moved.reshape(-1, 4, 2)
    out = np.concatenate([moved.min(1), moved.max(1)], axis=1)
    out[:, [0, 2]] = out[:, [0, 2]].clip(0, width)
    out[:, [1, 3]] = out[:, [1, 3]].clip(0, height)
    return out
