"""Where a viewer scene comes from: an image file plus a regions file, or proposed regions.

A regions file is JSON:
    {"boxes": [[x1, y1, x2, y2], ...],        # pixels (or "box_format": "xywh")
     "features": "regions.npz",              # optional, relative to this file: array "features"
     "instructions": ["grab the ...", ...]}  # optional examples for the page's dropdown
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core_model.data import proposals
from core_model.data.boxes import BoxError, as_boxes, xywh_to_xyxy
from core_model.data.scene import Scene, SceneError, load_image

ASSETS = Path(__file__).parent / "assets"
EXAMPLE_IMAGE = ASSETS / "example_scene.png"
EXAMPLE_REGIONS = ASSETS / "example_regions.json"
DEFAULT_EXAMPLES = [
    "grab the red bottle in the upper left box",
    "pick up the blue can on the right",
    "move the small white box to the lower right box",
]
MAX_PROPOSALS = 30   # enough for a tabletop scene; each is one row of the candidate table


@dataclass
class Regions:
    boxes: np.ndarray
    features: np.ndarray | None = None
    instructions: list[str] = field(default_factory=list)


def load_regions(path: str | Path) -> Regions:
    """Read and check a regions file; every problem raises SceneError naming the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise SceneError(f"regions file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"regions file {path} is not readable JSON: {exc}") from exc
    return parse_regions(text, str(path), features_dir=path.parent)


def parse_regions(text: str, source: str, features_dir: Path | None) -> Regions:
    """Check a regions file's text. `features_dir` is where a named features file is read from;
    None (an upload from the browser) refuses one, since the viewer reads no file the browser
    names."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SceneError(f"regions file {source} is not readable JSON: {exc}") from exc
    if not isinstance(data, dict) or "boxes" not in data:
        raise SceneError(f"regions file {source} must be a JSON object with a 'boxes' list")
    fmt = data.get("box_format", "xyxy")
    if fmt not in ("xyxy", "xywh"):
        raise SceneError(f"{source}: box_format must be 'xyxy' or 'xywh', not {fmt!r}")
    try:
        raw = data["boxes"]
        if fmt == "xywh":
            raw = [xywh_to_xyxy(*b) for b in raw]
        boxes = as_boxes(raw)
    except (BoxError, TypeError, ValueError) as exc:
        raise SceneError(f"{source}: {exc}") from exc
    features = None
    if data.get("features"):
        if features_dir is None:
            raise SceneError(f"{source} names a features file; an uploaded regions file cannot "
                             f"(the viewer reads no file the browser names): start tdu-viewer "
                             f"with --regions {source} to use it")
        features = _load_features(features_dir / data["features"], len(boxes))
    instructions = data.get("instructions", [])
    if not isinstance(instructions, list) or not all(isinstance(t, str) for t in instructions):
        raise SceneError(f"{source}: 'instructions' must be a list of strings")
    return Regions(boxes=boxes, features=features, instructions=instructions)


def regions_json(boxes: np.ndarray, instructions: list[str] = ()) -> str:
    """A regions file's text, one box a line (what load_regions and parse_regions read)."""
    rows = ",\n  ".join(json.dumps(b) for b in np.round(np.asarray(boxes, float), 1).tolist())
    return (f'{{"boxes": [\n  {rows}],\n "instructions": '
            f'{json.dumps(list(instructions), indent=2)}}}\n')


def write_regions(path: str | Path, boxes: np.ndarray, instructions: list[str] = ()) -> Path:
    """A regions file the viewer (and load_regions) reads back."""
    path = Path(path)
    path.write_text(regions_json(boxes, instructions))
    return path


def generated_scene(out: str | Path, seed: int = 0, max_instructions: int = 8
                    ) -> tuple[Path, Path]:
    """Draw one synthetic tabletop image with core_model.data.synth into `out` (PFN-PIC layout) and
    write `out`/regions.json next to it: the simulated detector's boxes (what training and
    evaluation score) and the image's instructions. Returns (image, regions file)."""
    from core_model.data.dataset import detect_regions
    from core_model.data.formats import read_split
    from core_model.data.synth import generate

    out = Path(out)
    generate("tabletop", out, images=1, seed=seed, fractions=(1.0, 0.0, 0.0), overwrite=True,
             progress=False)
    record = read_split(out, "train").records[0]
    boxes, _, _ = detect_regions(record, seed=seed)
    instructions = [text for obj in record.objects for text in obj.instructions[:1]]
    return record.image_path, write_regions(out / "regions.json", boxes,
                                            instructions[:max_instructions])


def _load_features(path: Path, n: int) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as npz:
            if "features" not in npz:
                raise SceneError(f"{path} has no 'features' array (has {sorted(npz.files)})")
            feats = np.asarray(npz["features"], dtype=np.float32)
    except (OSError, ValueError) as exc:
        raise SceneError(f"region features {path} cannot be read: {exc}") from exc
    if feats.ndim != 2 or feats.shape[0] != n:
        raise SceneError(f"{path}: features are {list(feats.shape)}; the regions file has "
                         f"{n} boxes (need [{n}, D])")
    return feats


def propose_regions(image: np.ndarray) -> np.ndarray:
    """Candidate boxes (xyxy pixels, best first) for an image that comes without any. An image
    where the proposer finds nothing (a blank wall) gets the whole image as its one region, so
    the page still opens and says so in the region count."""
    boxes = proposals.propose_regions(image, max_regions=MAX_PROPOSALS).boxes
    if len(boxes) == 0:
        h, w = image.shape[:2]
        return np.array([[0, 0, w, h]], np.float32)
    return boxes


def scene_from_files(image: str | Path | None, regions: str | Path | None
                     ) -> tuple[Scene, list[str]]:
    """(scene, example instructions) for the command line; no image means the bundled example."""
    if image is None:
        image, regions = EXAMPLE_IMAGE, regions or EXAMPLE_REGIONS
    img = load_image(image)
    if regions is None:
        return Scene(boxes=propose_regions(img), image=img), list(DEFAULT_EXAMPLES)
    found = load_regions(regions)
    try:
        scene = Scene(boxes=found.boxes, image=img, features=found.features)
    except BoxError as exc:
        raise SceneError(f"{regions} does not fit {image}: {exc}") from exc
    return scene, found.instructions or list(DEFAULT_EXAMPLES)
