"""PFN-PIC annotations (and anything written in the same layout) as checked records.

A folder holds en.train.jsonl, en.validation.jsonl, optionally en.test.jsonl, and image_file/*.png.
One line describes one image. Bad lines, objects and images are reported as `Problem`s and
skipped; everything else still loads, so one typo never hides a whole split. tdu's generated
benchmarks (core_model/data/synth) and merged datasets are written in this layout too; readers
reach it through core_model/data/formats.py.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from .boxes import xywh_to_xyxy
from .scene import SceneError, image_size_from_header, load_image

SPLITS = ("train", "validation", "test")
DEST_BOXES = ("tl", "tr", "bl", "br")
IMAGE_DIR = "image_file"
BOX_TOLERANCE = 2.0     # px a box may leave the image (annotation rounding); it is then clipped
HEADER_BYTES = 65536    # holds a PNG header and, in most JPEGs, the size marker
ANNOTATIONS = {split: f"en.{split}.jsonl" for split in SPLITS}   # test: tdu's data only
LAYOUT = f"en.{'/'.join(SPLITS)}.jsonl next to {IMAGE_DIR}/"


class DatasetError(ValueError):
    """The folder cannot be read as a dataset at all (no annotation file, unknown split)."""


@dataclass
class Problem:
    file: str                        # annotation file name, e.g. "en.train.jsonl"
    line: int                        # 1-based line number
    message: str
    object_index: int | None = None  # index in the line's "objects" list, when one object is bad
    image_file: str | None = None    # the line's image, when it could be read

    def __str__(self) -> str:
        where = f"{self.file} line {self.line}"
        if self.object_index is not None:
            where += f", object {self.object_index}"
        return f"{where}: {self.message}"


@dataclass
class ObjectRecord:
    box_xyxy: np.ndarray          # [4] float32 pixel corners, clipped inside the image
    dest_box: str                 # where to put it: a bin (tl, tr, bl, br) or a room place
    instructions: list[str]
    index: int                    # position in the line's "objects" list (stable id within an image)
    extra: dict = field(default_factory=dict)  # every other field (kind, instruction_info, ...)


@dataclass
class ImageRecord:
    image_path: Path
    image_file: str               # relative to image_file/, e.g. "12.png"; its stem names the .npz
    width: int
    height: int
    objects: list[ObjectRecord]
    source: str                   # "en.train.jsonl:12", where it came from
    extra: dict = field(default_factory=dict)  # pcd_file, domain, descriptions, ...

    @property
    def gt_boxes(self) -> np.ndarray:
        """[M, 4] float32 xyxy boxes of all objects, in `objects` order."""
        return np.stack([o.box_xyxy for o in self.objects]) if self.objects else \
            np.zeros((0, 4), np.float32)


@dataclass
class Split:
    name: str
    records: list[ImageRecord]
    problems: list[Problem]
    source: str                   # how the split was made, for logs

    @property
    def num_objects(self) -> int:
        return sum(len(r.objects) for r in self.records)

    @property
    def num_instructions(self) -> int:
        return sum(len(o.instructions) for r in self.records for o in r.objects)


def is_pfnpic(root: Path) -> bool:
    """A folder with any of the annotation files."""
    return any((root / name).is_file() for name in ANNOTATIONS.values())


def load_split(root, split: str, *, val_images: int = 20, seed: int = 0,
               decode: bool = False) -> Split:
    """Load one split of a PFN-PIC-layout folder.

    With en.test.jsonl present (tdu's generated data) the three files are used as they are.
    Without it (the published PFN-PIC) the official validation file is the test set and
    `val_images` images of the train file, picked by a hash of their name and `seed`, are the
    validation set, so no image is in two splits. `decode=True` also decodes every image
    (slow) to catch truncated files that have an intact header.
    """
    root = Path(root)
    if split not in SPLITS:
        raise DatasetError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    if not root.is_dir():
        raise DatasetError(f"dataset folder {root} does not exist")
    if (root / ANNOTATIONS["test"]).is_file():
        path = root / ANNOTATIONS[split]
        records, problems = read_annotations(path, root / IMAGE_DIR, decode=decode)
        return Split(split, records, problems, f"{path.name} (three-file layout)")
    if split == "test":
        path = root / ANNOTATIONS["validation"]
        records, problems = read_annotations(path, root / IMAGE_DIR, decode=decode)
        return Split(split, records, problems, f"{path.name} (the official validation file)")
    path = root / ANNOTATIONS["train"]
    records, problems = read_annotations(path, root / IMAGE_DIR, decode=decode)
    # Lines with problems take part in the draw too, so fixing one never moves other images.
    names = [r.image_file for r in records] + [p.image_file for p in problems if p.image_file]
    held = set(holdout_images(names, val_images, seed))
    keep = (lambda name: name in held) if split == "validation" else (lambda name: name not in held)
    # Problems of lines that name no image cannot be assigned: they are reported with train.
    problems = [p for p in problems
                if (keep(p.image_file) if p.image_file is not None else split == "train")]
    source = (f"{len(held)} images of {path.name} held out by hash (seed {seed})"
              if split == "validation" else f"{path.name} minus {len(held)} held-out images")
    return Split(split, [r for r in records if keep(r.image_file)], problems, source)


def holdout_images(image_files: list[str], count: int, seed: int = 0) -> list[str]:
    """The `count` image names with the smallest hash: stable under reordering and additions."""
    if count < 0:
        raise DatasetError(f"val_images must be >= 0; got {count}")
    ranked = sorted(set(image_files),
                    key=lambda n: hashlib.sha1(f"{seed}:{n}".encode()).hexdigest())
    return ranked[:count]


def read_annotations(path, image_dir, *, decode: bool = False
                     ) -> tuple[list[ImageRecord], list[Problem]]:
    """Parse one .jsonl file; every bad line or object becomes a Problem, the rest load."""
    path, image_dir = Path(path), Path(image_dir)
    if not path.is_file():
        raise DatasetError(f"annotation file {path} does not exist")
    records: list[ImageRecord] = []
    problems: list[Problem] = []
    seen: dict[str, int] = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, text in enumerate(f, start=1):
            if not text.strip():
                continue
            line_problems: list[Problem] = []
            record = _parse_line(text, path.name, number, image_dir, decode, line_problems)
            if record is not None and record.image_file in seen:
                line_problems.append(Problem(
                    path.name, number, f"image {record.image_file} was already described on "
                    f"line {seen[record.image_file]}; this line is skipped",
                    image_file=record.image_file))
                record = None
            problems.extend(line_problems)
            if record is not None:
                seen[record.image_file] = number
                records.append(record)
    return records, problems


def _parse_line(text: str, file: str, number: int, image_dir: Path, decode: bool,
                problems: list[Problem]) -> ImageRecord | None:
    def fail(message: str, image_file: str | None = None) -> None:
        problems.append(Problem(file, number, message, image_file=image_file))

    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        return fail(f"not valid JSON ({exc.msg} at column {exc.colno})")
    if not isinstance(data, dict):
        return fail(f"a line must be a JSON object; got {type(data).__name__}")
    name = data.get("image_file")
    if not isinstance(name, str) or not name.strip():
        return fail("missing or empty \"image_file\" (a string such as \"12.png\")")
    image_file = _image_name(name)
    if image_file is None:
        return fail(f"image_file {name!r} must be a relative path inside {IMAGE_DIR}/")
    objects = data.get("objects")
    if not isinstance(objects, list):
        return fail(f"\"objects\" must be a list; got {type(objects).__name__}", image_file)
    image_path = image_dir / image_file
    try:
        width, height = _image_size(image_path, decode)
    except (OSError, SceneError) as exc:
        return fail(f"image {image_file}: {exc}", image_file)
    declared = (data.get("width"), data.get("height"))
    if declared != (None, None) and declared != (width, height):
        return fail(f"the line says the image is {declared[0]}x{declared[1]} but "
                    f"{image_file} is {width}x{height}", image_file)
    parsed = []
    for i, obj in enumerate(objects):
        try:
            parsed.append(_parse_object(obj, i, width, height, data.get("domain")))
        except ValueError as exc:
            problems.append(Problem(file, number, str(exc), object_index=i, image_file=image_file))
    extra = {k: v for k, v in data.items() if k not in ("image_file", "objects", "width", "height")}
    return ImageRecord(image_path, image_file, width, height, parsed, f"{file}:{number}", extra)


def _image_name(name: str) -> str | None:
    """ "12.png" and "image_file/12.png" both mean image_file/12.png; nothing may escape it."""
    parts = PurePosixPath(name.replace("\\", "/")).parts
    if parts and parts[0] == IMAGE_DIR:
        parts = parts[1:]
    if not parts or parts[0] == "/" or ".." in parts or ":" in parts[0]:
        return None
    return "/".join(parts)


def _image_size(path: Path, decode: bool) -> tuple[int, int]:
    if not path.is_file():
        raise SceneError("file not found")
    if decode:
        image = load_image(path)
        return image.shape[1], image.shape[0]
    with open(path, "rb") as f:
        size = image_size_from_header(f.read(HEADER_BYTES))
        if size is None:            # a JPEG whose metadata pushes the size marker further
            f.seek(0)
            size = image_size_from_header(f.read())
    if size is None or min(size) <= 0:
        raise SceneError("not a readable PNG, JPEG, BMP, WebP or TIFF image (bad header)")
    return size


def _parse_object(obj, index: int, width: int, height: int,
                  domain: str | None = None) -> ObjectRecord:
    if not isinstance(obj, dict):
        raise ValueError(f"an object must be a JSON object; got {type(obj).__name__}")
    bbox = obj.get("bbox")
    if not isinstance(bbox, dict):
        raise ValueError("missing \"bbox\" {x, y, width, height}")
    values = []
    for key in ("x", "y", "width", "height"):
        v = bbox.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"bbox.{key} must be a finite number; got {v!r}")
        values.append(float(v))
    if values[2] <= 0 or values[3] <= 0:
        raise ValueError(f"bbox has no area (width {values[2]:g}, height {values[3]:g})")
    x1, y1, x2, y2 = xywh_to_xyxy(*values)
    t = BOX_TOLERANCE
    if x1 < -t or y1 < -t or x2 > width + t or y2 > height + t:
        raise ValueError(f"bbox [{x1:g}, {y1:g}, {x2:g}, {y2:g}] (xyxy) lies outside the "
                         f"{width}x{height} image")
    box = np.array([max(x1, 0), max(y1, 0), min(x2, width), min(y2, height)], np.float32)
    if box[2] <= box[0] or box[3] <= box[1]:
        raise ValueError("bbox has no area inside the image")
    dest = obj.get("dest_box")
    if domain == "room":  # a WRS-style room names a furniture place, e.g. "shelf/2"
        if not isinstance(dest, str) or not dest:
            raise ValueError(f"dest_box must name a place in the room; got {dest!r}")
    elif dest not in DEST_BOXES:
        raise ValueError(f"dest_box must be one of {', '.join(DEST_BOXES)}; got {dest!r}")
    instructions = obj.get("instructions")
    if not isinstance(instructions, list) or not all(
            isinstance(s, str) and s.strip() for s in instructions):
        raise ValueError("\"instructions\" must be a list of non-empty strings")
    extra = {k: v for k, v in obj.items() if k not in ("bbox", "dest_box", "instructions")}
    return ObjectRecord(box, dest, list(instructions), index, extra)
