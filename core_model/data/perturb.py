"""Robustness sets (`tdu data perturb`): one split of a generated folder with its instructions
changed one way, for evaluation only; `tdu eval --data OUT --split SPLIT` scores them like any
split. Images are not copied (OUT/image_file links to the source's) except for "camera".

- typo: every instruction with 1-2 character edits in 1-2 content words (`typo_instruction`);
- paraphrase: the instructions that contain a phrase of PARAPHRASE_SYNONYMS, with every such
  phrase replaced (words training never reads);
- absent: instructions changed to name a kind or colour the scene lacks; info "absent" makes
  the top-1 metric ask that no region pass 0.5;
- relation: the instructions that need context and whose target has a look-alike in the scene
  (same kind, colour, pattern and size), unchanged: only relation, extreme or place words
  separate the two;
- camera: every instruction unchanged, every image redrawn through a camera and lighting the
  generator never renders (core_model/data/camera.py), its boxes moved with it; the images
  are written to OUT/image_file.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np

from .camera import DEFAULT_CAMERA, CameraSettings, camera_variant
from .noise import absent_instruction, paraphrase, typo_instruction
from .pfnpic import DatasetError
from .samples import stable_seed
from .scene import load_image
from .synth.catalog import COLOURS, KIND_NOUNS

PERTURB_KINDS = ("typo", "paraphrase", "absent", "relation", "camera")


def look(obj: dict) -> tuple | None:
    """An object's kind and attributes as words name them; None where the data has no kind."""
    if obj.get("kind") is None:
        return None
    attributes = obj.get("attributes") or {}
    return obj["kind"], tuple(sorted((k, v) for k, v in attributes.items() if k != "place"))


def perturbed(text: str, info: dict, kind: str, record: dict, position: int,
              rng: np.random.Generator) -> tuple[str, dict] | None:
    """One instruction of `record`'s object `position` in the set `kind`, or None: not in it."""
    if kind == "typo":
        new, edits = typo_instruction(text, rng)
        return (new, {**info, "perturbed": "typo", "typo_edits": edits}) if edits else None
    if kind == "camera":
        return text, {**info, "perturbed": "camera"}
    if kind == "paraphrase":
        new, count = paraphrase(text, rng)
        return (new, {**info, "perturbed": "paraphrase"}) if count else None
    objects = record["objects"]
    if kind == "absent":
        kinds = {o.get("kind") for o in objects} - {None}
        colours = {(o.get("attributes") or {}).get("colour") for o in objects} - {None}
        new = absent_instruction(text, info.get("mentions") or {}, kinds, colours,
                                 KIND_NOUNS, tuple(COLOURS), rng)
        return (new, {**info, "perturbed": "absent", "absent": True}) if new else None
    mine = look(objects[position])
    twins = mine is not None and any(look(o) == mine for k, o in enumerate(objects)
                                     if k != position)
    return (text, {**info, "perturbed": "relation"}) if twins and info.get("needs_context") \
        else None


def perturb_split(source: str | Path, out: str | Path, kind: str, split: str = "test",
                  seed: int = 0, overwrite: bool = False) -> dict:
    """Write the set; returns {"images", "instructions_in", "instructions_out"}. Each image's
    draws depend only on (seed, kind, image), so the set is the same on every machine."""
    if kind not in PERTURB_KINDS:
        raise ValueError(f"perturbation {kind!r}; one of {', '.join(PERTURB_KINDS)}")
    source, out = Path(source), Path(out)
    lines_file = source / f"en.{split}.jsonl"
    if not lines_file.is_file():
        raise DatasetError(f"{lines_file} does not exist: perturb wants a generated or "
                           f"PFN-PIC-layout folder with that split")
    if out.exists():
        if not overwrite:
            raise FileExistsError(f"{out} exists; pass --overwrite or choose another --out")
        shutil.rmtree(out)
    out.mkdir(parents=True)
    kept, total, images, written = [], 0, 0, []
    for line in lines_file.read_text().splitlines():
        if not line.strip():
            continue
        record = json.loads(line)
        images += 1
        rng = np.random.default_rng(stable_seed(seed, kind, record.get("image_file")))
        if kind == "camera":
            redraw(record, source / "image_file", out / "image_file", rng)
        for position, obj in enumerate(record.get("objects", [])):
            infos = obj.get("instruction_info") or [{} for _ in obj.get("instructions", [])]
            texts, new_infos = [], []
            for text, info in zip(obj.get("instructions", []), infos, strict=False):
                total += 1
                changed = perturbed(text, info or {}, kind, record, position, rng)
                if changed is not None:
                    texts.append(changed[0])
                    new_infos.append(changed[1])
            obj["instructions"], obj["instruction_info"] = texts, new_infos
            kept.append(len(texts))
        written.append(json.dumps(record))
    (out / f"en.{split}.jsonl").write_text("\n".join(written) + "\n")
    meta_file = source / "synth.json"
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {"domain": "tabletop"}
    meta["perturbed"] = {"kind": kind, "split": split, "seed": seed, "source": str(source)}
    (out / "synth.json").write_text(json.dumps(meta, indent=2))
    if kind != "camera":
        os.symlink((source / "image_file").resolve(), out / "image_file")
    return {"images": images, "instructions_in": total, "instructions_out": sum(kept)}


def redraw(record: dict, images_in: Path, images_out: Path, rng: np.random.Generator,
           settings: CameraSettings = DEFAULT_CAMERA) -> None:
    """Write the record's image through another camera and move its objects' boxes."""
    name = record["image_file"]
    image = load_image(images_in / name)
    objects = record.get("objects", [])
    boxes = np.array([[o["bbox"]["x"], o["bbox"]["y"], o["bbox"]["x"] + o["bbox"]["width"],
                       o["bbox"]["y"] + o["bbox"]["height"]] for o in objects], np.float64)
    image, boxes = camera_variant(image, boxes, rng, settings)
    for obj, (x1, y1, x2, y2) in zip(objects, boxes, strict=True):
        obj["bbox"] = {"x": round(float(x1)), "y": round(float(y1)),
                       "width": max(1, round(float(x2 - x1))),
                       "height": max(1, round(float(y2 - y1)))}
    images_out.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(images_out / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise DatasetError(f"cannot write {images_out / name}")
