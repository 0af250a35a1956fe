"""Precomputed detector regions, one .npz per image in UNITER's layout (BUTD Faster R-CNN output).

Fields: `features` [K, D] (D = 2048 for BUTD), `norm_bb` [K, 6] = x1/W, y1/H, x2/W, y2/H, w/W, h/H,
`conf` [K] and optionally `soft_labels` [K, C], all float16. BUTD's raw `boxes` [K, 4] pixels and
`image_w`/`image_h` are read when present. Any file that does not fit is refused with the file
and the field named, since a silently wrong region list only shows up later as bad accuracy.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CONF_THRESHOLD, MIN_BB, MAX_BB = 0.2, 10, 100   # UNITER's num_bb rule
TOLERANCE_PX = 2.0                              # how far a box may leave the image before refusal


class FeatureFileError(ValueError):
    """A feature file that is missing, unreadable or inconsistent."""


@dataclass
class RegionFeatures:
    boxes: np.ndarray                 # [K, 4] float32 xyxy pixels, clipped to the image
    features: np.ndarray              # [K, D] float32
    conf: np.ndarray                  # [K] float32, descending
    soft_labels: np.ndarray | None    # [K, C] float32 class probabilities (index 0: background)
    width: int
    height: int

    def __len__(self) -> int:
        return len(self.boxes)


def feature_path(features_dir, image_file: str) -> Path:
    """The .npz of an image: same stem as the image file ("12.png" -> DIR/12.npz)."""
    return Path(features_dir) / (Path(image_file).stem + ".npz")


def num_bb(conf: np.ndarray, conf_threshold: float = CONF_THRESHOLD, min_bb: int = MIN_BB,
           max_bb: int = MAX_BB) -> int:
    """UNITER's count of regions kept: the confident ones, at least min_bb, at most max_bb."""
    return int(min(len(conf), max_bb, max(min_bb, int((conf > conf_threshold).sum()))))


def read_region_features(path, width: int | None = None, height: int | None = None,
                         expected_dim: int | None = None, *, conf_threshold: float = CONF_THRESHOLD,
                         min_bb: int = MIN_BB, max_bb: int = MAX_BB) -> RegionFeatures:
    """Load one image's regions, sorted by confidence and cut to UNITER's num_bb rows.

    The image size comes from `width`/`height` or the file's image_w/image_h (they must agree).
    """
    path = Path(path)

    def fail(message: str) -> FeatureFileError:
        return FeatureFileError(f"{path}: {message}")

    if not path.is_file():
        raise fail("feature file not found")
    try:
        npz = np.load(path, allow_pickle=False)
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise ValueError("a single array (.npy), not an archive of named fields")
        with npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise fail(f"not a readable .npz file ({exc})") from exc

    def array(name: str, ndim: int, columns: int | None = None) -> np.ndarray:
        arr = data[name]
        if arr.dtype.kind not in "fiu" or arr.ndim != ndim or (
                columns is not None and arr.shape[1] != columns):
            want = "[K]" if ndim == 1 else f"[K, {columns if columns is not None else 'D'}]"
            raise fail(f"field '{name}' must be a numeric array of shape {want}; got "
                       f"{list(arr.shape)} {arr.dtype}")
        arr = arr.astype(np.float32)
        if not np.isfinite(arr).all():
            row = int(np.where(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1))[0][0])
            raise fail(f"field '{name}' has NaN or infinity (row {row})")
        return arr

    for name in ("features", "conf"):
        if name not in data:
            raise fail(f"missing field '{name}' (fields present: {', '.join(sorted(data))})")
    if "norm_bb" not in data and "boxes" not in data:
        raise fail("missing field 'norm_bb' (or BUTD's pixel 'boxes')")
    features = array("features", 2)
    k = len(features)
    if k == 0:
        raise fail("field 'features' has no regions (K = 0)")
    if expected_dim is not None and features.shape[1] != expected_dim:
        raise fail(f"field 'features' has dimension {features.shape[1]}; the model expects "
                   f"{expected_dim}")
    width, height = _image_size(data, width, height, fail)
    fields = {"conf": array("conf", 1)}
    if "norm_bb" in data:
        fields["norm_bb"] = array("norm_bb", 2, 6)
    if "boxes" in data:
        fields["boxes"] = array("boxes", 2, 4)
    if "soft_labels" in data:
        fields["soft_labels"] = array("soft_labels", 2)
    for name, arr in fields.items():
        if len(arr) != k:
            raise fail(f"field '{name}' has {len(arr)} rows but 'features' has {k}")

    scale = np.array([width, height, width, height], np.float32)
    if "boxes" in fields:
        boxes = fields["boxes"]
        if "norm_bb" in fields:
            off = np.abs(fields["norm_bb"][:, :4] * scale - boxes).max(axis=1)
            if off.max() > TOLERANCE_PX + 1e-3 * max(width, height):
                raise fail(f"fields 'boxes' and 'norm_bb' disagree by {off.max():.1f} px "
                           f"(row {int(off.argmax())}) for a {width}x{height} image")
        name = "boxes"
    else:
        boxes = fields["norm_bb"][:, :4] * scale
        name = "norm_bb"
    # float16 norm_bb is precise to ~1/2000 of the image side: allow that on top of the tolerance.
    slack = TOLERANCE_PX + 1e-3 * max(width, height)
    bad = np.where((boxes[:, 0] < -slack) | (boxes[:, 1] < -slack) | (boxes[:, 2] > width + slack)
                   | (boxes[:, 3] > height + slack))[0]
    if bad.size:
        raise fail(f"field '{name}' row {int(bad[0])} = {np.round(boxes[bad[0]], 1).tolist()} px "
                   f"lies outside the {width}x{height} image")
    boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, width)
    boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, height)
    thin = np.where((boxes[:, 2] <= boxes[:, 0]) | (boxes[:, 3] <= boxes[:, 1]))[0]
    if thin.size:
        raise fail(f"field '{name}' row {int(thin[0])} has no area inside the image")

    order = np.argsort(-fields["conf"], kind="stable")
    order = order[:num_bb(fields["conf"], conf_threshold, min_bb, max_bb)]
    soft = fields.get("soft_labels")
    return RegionFeatures(boxes[order], features[order], fields["conf"][order],
                          None if soft is None else soft[order], width, height)


def _image_size(data: dict, width: int | None, height: int | None, fail) -> tuple[int, int]:
    stored = None
    if "image_w" in data or "image_h" in data:
        values = [np.asarray(data.get(k, [])).reshape(-1) for k in ("image_w", "image_h")]
        if any(v.size != 1 or v.dtype.kind not in "iuf" or not np.isfinite(v[0])
               or v[0] != int(v[0]) for v in values):
            raise fail("fields 'image_w' and 'image_h' must both be single integers")
        stored = (int(values[0][0]), int(values[1][0]))
    given = None if width is None and height is None else (width, height)
    if given is not None and (given[0] is None or given[1] is None):
        raise fail("pass both width and height, or neither")
    if given and stored and given != stored:
        raise fail(f"the file says the image is {stored[0]}x{stored[1]} (image_w, image_h) "
                   f"but it is {given[0]}x{given[1]}")
    size = given or stored
    if size is None:
        raise fail("no image size: the file has no image_w/image_h, so pass width and height")
    if min(size) <= 0:
        raise fail(f"image size {size[0]}x{size[1]} is not positive")
    return size


def write_region_features(path, boxes: np.ndarray, features: np.ndarray, conf: np.ndarray,
                          width: int, height: int, soft_labels: np.ndarray | None = None) -> Path:
    """Write one image's regions in UNITER's layout (float16) plus image_w/image_h.

    Writes to a temporary file first, so an interrupted run never leaves a half-written .npz.
    """
    path = Path(path)
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    features = np.asarray(features, np.float32)
    conf = np.asarray(conf, np.float32).reshape(-1)
    if features.ndim != 2 or len(features) != len(boxes) or len(conf) != len(boxes):
        raise FeatureFileError(f"{path}: need boxes [K, 4], features [K, D] and conf [K] with the "
                               f"same K; got {list(boxes.shape)}, {list(features.shape)}, "
                               f"{list(conf.shape)}")
    if np.abs(features).max(initial=0) > np.finfo(np.float16).max:
        raise FeatureFileError(f"{path}: features exceed the float16 range (|x| > 65504)")
    w, h = float(width), float(height)
    norm = boxes / np.array([w, h, w, h], np.float32)
    norm_bb = np.concatenate([norm, norm[:, 2:3] - norm[:, 0:1], norm[:, 3:4] - norm[:, 1:2]], 1)
    arrays = {"features": features.astype(np.float16), "norm_bb": norm_bb.astype(np.float16),
              "conf": conf.astype(np.float16), "image_w": np.int64(width),
              "image_h": np.int64(height)}
    if soft_labels is not None:
        soft = np.asarray(soft_labels, np.float32)
        if soft.ndim != 2 or len(soft) != len(boxes):
            raise FeatureFileError(f"{path}: soft_labels must be [{len(boxes)}, C]; got "
                                   f"{list(soft.shape)}")
        arrays["soft_labels"] = soft.astype(np.float16)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    return path
