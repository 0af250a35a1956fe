"""Box geometry shared by data, model and viewer: one convention, pixel xyxy floats."""

from __future__ import annotations

import numpy as np


class BoxError(ValueError):
    """A box that is malformed or does not fit its image."""


def xywh_to_xyxy(x: float, y: float, width: float, height: float) -> list[float]:
    """PFN-PIC stores top-left corner plus size; everything inside tdu uses corners."""
    return [float(x), float(y), float(x) + float(width), float(y) + float(height)]


def as_boxes(boxes, *, name: str = "boxes") -> np.ndarray:
    """Return boxes as a float32 [N, 4] array of xyxy corners, or raise BoxError."""
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 4)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise BoxError(f"{name} must have shape [N, 4] (x1, y1, x2, y2); got {list(arr.shape)}")
    if not np.isfinite(arr).all():
        bad = int(np.where(~np.isfinite(arr).all(axis=1))[0][0])
        raise BoxError(f"{name}[{bad}] has a NaN or infinite coordinate: {arr[bad].tolist()}")
    thin = np.where((arr[:, 2] <= arr[:, 0]) | (arr[:, 3] <= arr[:, 1]))[0]
    if thin.size:
        raise BoxError(f"{name}[{int(thin[0])}] has no area (need x2 > x1 and y2 > y1): "
                       f"{arr[thin[0]].tolist()}")
    return arr.astype(np.float32)


def check_inside(boxes: np.ndarray, width: int, height: int, *, name: str = "boxes",
                 tolerance: float = 1.0) -> None:
    """Raise BoxError naming the first box that leaves the image by more than `tolerance` px."""
    outside = np.where((boxes[:, 0] < -tolerance) | (boxes[:, 1] < -tolerance)
                       | (boxes[:, 2] > width + tolerance) | (boxes[:, 3] > height + tolerance))[0]
    if outside.size:
        i = int(outside[0])
        raise BoxError(f"{name}[{i}] = {np.round(boxes[i], 1).tolist()} lies outside the "
                       f"{width}x{height} image")


def clip_boxes(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    out = boxes.copy()
    out[:, [0, 2]] = out[:, [0, 2]].clip(0, width)
    out[:, [1, 3]] = out[:, [1, 3]].clip(0, height)
    return out


def location_features(boxes: np.ndarray, width: int, height: int) -> np.ndarray:
    """The paper's 7-d location [x1, y1, x2, y2, w, h, w*h], each normalised to the image."""
    b = np.asarray(boxes, dtype=np.float32).reshape(-1, 4)
    x1, y1, x2, y2 = b[:, 0] / width, b[:, 1] / height, b[:, 2] / width, b[:, 3] / height
    w, h = x2 - x1, y2 - y1
    return np.stack([x1, y1, x2, y2, w, h, w * h], axis=1).astype(np.float32)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in `a` [N, 4] with every box in `b` [M, 4] -> [N, M]."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ix1 = np.maximum(a[:, None, 0], b[None, :, 0])
    iy1 = np.maximum(a[:, None, 1], b[None, :, 1])
    ix2 = np.minimum(a[:, None, 2], b[None, :, 2])
    iy2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = (ix2 - ix1).clip(0) * (iy2 - iy1).clip(0)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
