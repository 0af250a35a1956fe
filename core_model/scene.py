"""A scene: an image (optional) and its regions, validated once at the door."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .boxes import as_boxes, check_inside, location_features

MAX_IMAGE_PIXELS = 40_000_000   # about 7,000 x 5,700: larger images are refused, not decoded


class SceneError(ValueError):
    pass


@dataclass
class Scene:
    boxes: np.ndarray                     # [N, 4] xyxy pixels
    image: np.ndarray | None = None       # [H, W, 3] uint8 RGB
    features: np.ndarray | None = None    # [N, D] precomputed region features
    width: int | None = None              # image size; read from `image` when it is given
    height: int | None = None

    def __post_init__(self) -> None:
        if self.image is not None:
            img = np.asarray(self.image)
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise SceneError(f"image must be an [H, W, 3] uint8 RGB array; got "
                                 f"{list(img.shape)} {img.dtype}")
            self.image = img
            self.height, self.width = img.shape[:2]
        if not self.width or not self.height:
            raise SceneError("a scene needs its image or its image size (width, height)")
        self.boxes = as_boxes(self.boxes)
        if len(self.boxes) == 0:
            raise SceneError("a scene needs at least one region")
        check_inside(self.boxes, self.width, self.height)
        if self.features is not None:
            feats = np.asarray(self.features, dtype=np.float32)
            if feats.ndim != 2 or feats.shape[0] != len(self.boxes):
                raise SceneError(f"features must be [{len(self.boxes)}, D] (one row per box); "
                                 f"got {list(feats.shape)}")
            if not np.isfinite(feats).all():
                raise SceneError(f"features of region {int(np.where(~np.isfinite(feats))[0][0])}"
                                 f" contain NaN or infinity")
            self.features = feats

    def __len__(self) -> int:
        return len(self.boxes)

    def locations(self) -> np.ndarray:
        return location_features(self.boxes, self.width, self.height)


def load_image(path, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """Read an image file as RGB uint8, refusing huge or corrupt files with a clear message."""
    data = np.fromfile(str(path), dtype=np.uint8)
    return decode_image(data.tobytes(), name=str(path), max_pixels=max_pixels)


def decode_image(data: bytes, name: str = "image", max_pixels: int = MAX_IMAGE_PIXELS
                 ) -> np.ndarray:
    if not data:
        raise SceneError(f"{name} is empty (0 bytes)")
    size = image_size_from_header(data)
    if size is not None and size[0] * size[1] > max_pixels:
        raise SceneError(f"{name} is {size[0]} x {size[1]} pixels; the limit is "
                         f"{max_pixels:,} pixels")
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if arr is None:
        raise SceneError(f"{name} is not a readable image (corrupt, truncated or not an image)")
    if arr.shape[0] * arr.shape[1] > max_pixels:
        raise SceneError(f"{name} is {arr.shape[1]} x {arr.shape[0]} pixels; the limit is "
                         f"{max_pixels:,} pixels")
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)


def image_size_from_header(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header without decoding, so a 20,000 x 20,000 image
    is refused before it costs 1.2 GB of memory."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                i += 1
                continue
            marker = data[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                i += 2
                continue
            length = int.from_bytes(data[i + 2:i + 4], "big")
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7],
                                                                                "big")
            i += 2 + length
    return None


def crop_regions(image: np.ndarray, boxes: np.ndarray, size: int) -> np.ndarray:
    """Each box resized to size x size, as uint8 [N, 3, size, size] (what the CNN reads)."""
    h, w = image.shape[:2]
    out = np.empty((len(boxes), 3, size, size), dtype=np.uint8)
    for i, (x1, y1, x2, y2) in enumerate(np.asarray(boxes)):
        x1, y1 = int(np.clip(np.floor(x1), 0, w - 1)), int(np.clip(np.floor(y1), 0, h - 1))
        x2, y2 = int(np.clip(np.ceil(x2), x1 + 1, w)), int(np.clip(np.ceil(y2), y1 + 1, h))
        crop = cv2.resize(image[y1:y2, x1:x2], (size, size), interpolation=cv2.INTER_AREA)
        out[i] = crop.transpose(2, 0, 1)
    return out
