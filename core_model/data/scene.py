"""A scene: an image (optional) and its regions, validated once at the door."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .boxes import as_boxes, check_inside, location_features

MAX_IMAGE_PIXELS = 40_000_000   # about 7,000 x 5,700: larger images are refused, not decoded
# Each candidate's sequence holds every region, so scoring costs grow with N^2 (memory is kept
# bounded by chunking, core_model/scoring/scorer.py); 300 is well above any scene of the paper's data.
MAX_REGIONS = 300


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
        if len(self.boxes) > MAX_REGIONS:
            raise SceneError(f"a scene takes at most {MAX_REGIONS} regions; got "
                             f"{len(self.boxes)} (keep the most confident proposals)")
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
    """RGB uint8 from the bytes of a PNG, JPEG, BMP, WebP or TIFF file. The size is read from
    the header first, so an image over `max_pixels` is refused before any pixel is decoded."""
    if not data:
        raise SceneError(f"{name} is empty (0 bytes)")
    kind = image_format(data)
    if kind is None:
        raise SceneError(f"{name} is not a PNG, JPEG, BMP, WebP or TIFF image (those are the "
                         f"formats tdu reads)")
    size = image_size_from_header(data)
    if size is None:
        raise SceneError(f"{name} is not a readable {kind} image (its header is truncated or "
                         f"corrupt)")
    if size[0] * size[1] > max_pixels:
        raise SceneError(f"{name} is {size[0]} x {size[1]} pixels; the limit is "
                         f"{max_pixels:,} pixels")
    arr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if arr is None:
        raise SceneError(f"{name} is not a readable image (corrupt, truncated or not an image)")
    if arr.shape[0] * arr.shape[1] > max_pixels:
        raise SceneError(f"{name} is {arr.shape[1]} x {arr.shape[0]} pixels; the limit is "
                         f"{max_pixels:,} pixels")
    return cv2.cvtColor(arr, cv2.COLOR_BGR2RGB)


def image_format(data: bytes) -> str | None:
    """The format tdu accepts that these bytes start like, or None (the allow-list)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "PNG"
    if data[:3] == b"\xff\xd8\xff":
        return "JPEG"
    if data[:2] == b"BM":
        return "BMP"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "WebP"
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return "TIFF"
    return None


def _png_size(data: bytes) -> tuple[int, int] | None:
    if len(data) < 24 or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    i = 2
    while i + 9 < len(data):
        if data[i] != 0xFF:
            i += 1
            continue
        marker = data[i + 1]
        if marker in (0xD8, 0x01, 0xFF) or 0xD0 <= marker <= 0xD7:
            i += 1 if marker == 0xFF else 2
            continue
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            return int.from_bytes(data[i + 7:i + 9], "big"), int.from_bytes(data[i + 5:i + 7],
                                                                            "big")
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


def _bmp_size(data: bytes) -> tuple[int, int] | None:
    if len(data) < 26:
        return None
    header = int.from_bytes(data[14:18], "little")
    if header == 12:  # OS/2 BITMAPCOREHEADER: 16-bit sizes
        return int.from_bytes(data[18:20], "little"), int.from_bytes(data[20:22], "little")
    return (abs(int.from_bytes(data[18:22], "little", signed=True)),
            abs(int.from_bytes(data[22:26], "little", signed=True)))


def _webp_size(data: bytes) -> tuple[int, int] | None:
    chunk = data[12:16]
    if chunk == b"VP8 " and len(data) >= 30:      # lossy: 14-bit sizes after the key frame tag
        return (int.from_bytes(data[26:28], "little") & 0x3FFF,
                int.from_bytes(data[28:30], "little") & 0x3FFF)
    if chunk == b"VP8L" and len(data) >= 25:      # lossless: 14 + 14 bits after the signature
        bits = int.from_bytes(data[21:25], "little")
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8X" and len(data) >= 30:      # extended: 24-bit canvas size minus one
        return (int.from_bytes(data[24:27], "little") + 1,
                int.from_bytes(data[27:30], "little") + 1)
    return None


def _tiff_size(data: bytes) -> tuple[int, int] | None:
    """ImageWidth (256) and ImageLength (257) of the first directory. Only the first page is
    read by OpenCV's imdecode too."""
    order = "little" if data[:2] == b"II" else "big"
    offset = int.from_bytes(data[4:8], order)
    if offset + 2 > len(data):
        return None
    count = int.from_bytes(data[offset:offset + 2], order)
    size: dict[int, int] = {}
    for k in range(count):
        entry = data[offset + 2 + 12 * k:offset + 14 + 12 * k]
        if len(entry) < 12:
            return None
        tag, kind = int.from_bytes(entry[0:2], order), int.from_bytes(entry[2:4], order)
        if tag in (256, 257):
            width = 2 if kind == 3 else 4   # SHORT or LONG
            size[tag] = int.from_bytes(entry[8:8 + width], order)
    if 256 not in size or 257 not in size:
        return None
    return size[256], size[257]


HEADER_READERS = {"PNG": _png_size, "JPEG": _jpeg_size, "BMP": _bmp_size, "WebP": _webp_size,
                  "TIFF": _tiff_size}


def image_size_from_header(data: bytes) -> tuple[int, int] | None:
    """(width, height) from the header of an accepted format without decoding, so a
    20,000 x 20,000 image is refused before it costs 1.2 GB of memory; None when unknown."""
    kind = image_format(data)
    return None if kind is None else HEADER_READERS[kind](data)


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
