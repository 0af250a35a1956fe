"""Writing a synthetic benchmark in PFN-PIC's layout: splits by image, jsonl, PNGs, synth.json.

Image k is drawn from its own generator, seeded by (seed, domain, k), so an image does not
depend on the others: the same seed gives byte-identical files, in any order or any number of
worker processes.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from .catalog import KINDS

VERSION = "1"
DOMAINS = ("tabletop", "room")
SPLITS = ("train", "validation", "test")
DEFAULT_FRACTIONS = (0.86, 0.07, 0.07)
OUTPUTS = ("synth.json",) + tuple(f"en.{s}.jsonl" for s in SPLITS)
# Huffman-only zlib: for these noisy photos it is both the fastest and the smallest we found
PNG_FLAGS = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY,
             cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY]


class SynthError(ValueError):
    """Bad arguments to the generator, or an output folder it must not overwrite."""


_GRAMMAR = None


def _grammar():
    global _GRAMMAR
    if _GRAMMAR is None:
        from ...model.tokenizer import InstructionTokenizer
        from .grammar import Grammar
        _GRAMMAR = Grammar(InstructionTokenizer())
    return _GRAMMAR


def image_rng(seed: int, domain: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, DOMAINS.index(domain), index])


def make_image(domain: str, seed: int, index: int) -> tuple[dict, bytes]:
    """One image and its jsonl record (image_file set, split not yet known)."""
    from ..synth import room, tabletop
    rng = image_rng(seed, domain, index)
    scene = (tabletop if domain == "tabletop" else room).render(rng)
    grammar = _grammar()
    anchors = grammar.anchor_names(scene)
    objects = []
    for i, obj in enumerate(scene.objects):
        insts = grammar.instructions(scene, i, rng, anchors)
        x1, y1, x2, y2 = obj.box
        objects.append({
            "bbox": {"x": x1, "y": y1, "width": x2 - x1, "height": y2 - y1},
            "dest_box": obj.dest,
            "instructions": [inst.text for inst in insts],
            "kind": obj.kind,
            "attributes": {"colour": obj.colour, "pattern": obj.pattern, "size": obj.size,
                           "place": obj.place},
            "instruction_info": [inst.info() for inst in insts],
        })
    name = f"{index:06d}.png"
    record = {"image_file": name, "pcd_file": None, "width": scene.width,
              "height": scene.height, "domain": domain,
              "descriptions": grammar.descriptions(scene, rng), "objects": objects}
    ok, png = cv2.imencode(".png", cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR),
                           PNG_FLAGS)
    if not ok:
        raise RuntimeError(f"OpenCV could not encode image {name}")
    return record, png.tobytes()


def _make(args: tuple[str, int, int]) -> tuple[dict, bytes]:
    return make_image(*args)


def _worker_init() -> None:
    """One OpenCV thread per worker process: the processes already fill the cores."""
    cv2.setNumThreads(1)


def parse_fractions(text: str | tuple | list) -> tuple[float, float, float]:
    parts = text.split(",") if isinstance(text, str) else list(text)
    try:
        values = tuple(float(p) for p in parts)
    except ValueError as exc:
        raise SynthError(f"split fractions must be three numbers like 0.86,0.07,0.07; got "
                         f"{text!r}") from exc
    if len(values) != 3 or any(not np.isfinite(v) or v < 0 for v in values):
        raise SynthError(f"split fractions must be three non-negative numbers (train, "
                         f"validation, test); got {text!r}")
    if abs(sum(values) - 1.0) > 1e-6:
        raise SynthError(f"split fractions must add up to 1; {text!r} adds up to "
                         f"{sum(values):g}")
    return values  # type: ignore[return-value]


def split_counts(images: int, fractions: tuple[float, float, float]) -> list[int]:
    """Images per split by largest remainder; a split with a share above 0 gets at least one
    image when there are enough to go round."""
    raw = np.array(fractions) * images
    counts = np.floor(raw).astype(int)
    for k in np.argsort(-(raw - counts), kind="stable")[:images - counts.sum()]:
        counts[k] += 1
    wanted = [k for k in range(3) if fractions[k] > 0]
    if images >= len(wanted):
        for k in wanted:
            if counts[k] == 0:
                counts[int(np.argmax(counts))] -= 1
                counts[k] = 1
    return counts.tolist()


def _prepare(out: Path, overwrite: bool) -> None:
    """Make `out` ready; with `overwrite`, delete only what an earlier run wrote there."""
    if out.exists() and not out.is_dir():
        raise SynthError(f"{out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise SynthError(f"{out} is not empty; choose a new folder or pass --overwrite "
                             f"to replace an earlier `tdu synth` output there")
        images = out / "image_file"
        foreign = [p.name for p in out.iterdir() if p.name not in OUTPUTS + ("image_file",)]
        foreign += [f"image_file/{p.name}" for p in (images.iterdir() if images.is_dir()
                                                     else ()) if p.suffix != ".png"]
        if foreign and not (out / "synth.json").is_file():
            raise SynthError(f"{out} holds files that `tdu synth` did not write (for example "
                             f"{foreign[0]}) and no synth.json, so it is not a `tdu synth` "
                             f"output; refusing to delete anything there")
        for name in OUTPUTS:
            (out / name).unlink(missing_ok=True)
        if images.is_dir():
            for png in images.glob("*.png"):
                png.unlink()
    (out / "image_file").mkdir(parents=True, exist_ok=True)


def generate(domain: str, out: Path | str, images: int, seed: int,
             fractions: tuple[float, float, float] = DEFAULT_FRACTIONS, workers: int = 1,
             overwrite: bool = False, progress: bool = True) -> dict:
    """Write `images` scenes of `domain` into `out` in PFN-PIC's layout; returns a summary.
    With `workers` > 1 the images are drawn in fresh (spawned) processes, so a script that
    calls this must do so under `if __name__ == "__main__":`."""
    if domain not in DOMAINS:
        raise SynthError(f"unknown domain {domain!r}; choose one of {', '.join(DOMAINS)}")
    if not isinstance(images, int) or images < 1:
        raise SynthError(f"--images must be a positive whole number; got {images!r}")
    if not isinstance(seed, int) or seed < 0:
        raise SynthError(f"--seed must be a whole number >= 0; got {seed!r}")
    if workers < 1:
        raise SynthError(f"--workers must be at least 1; got {workers}")
    fractions = parse_fractions(fractions)
    out = Path(out)
    _prepare(out, overwrite)
    from tqdm import tqdm

    counts = split_counts(images, fractions)
    order = np.random.default_rng([seed, DOMAINS.index(domain), 2**31]).permutation(images)
    split_of = np.empty(images, dtype=int)
    split_of[order] = np.repeat(np.arange(3), counts)
    stats = {"objects": 0, "instructions": 0, "needs_context": 0, "misspelled": 0,
             "planted": {"OOV": 0, "AE": 0, "ER": 0, "IVI": 0},
             "kinds": {}, "object_kinds": dict.fromkeys(KINDS, 0)}
    start = time.perf_counter()
    jobs = [(domain, seed, k) for k in range(images)]
    # spawned, not forked: a forked child can hang on OpenCV's or the tokenizer's thread state
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init) if workers > 1 else None
    files = {s: open(out / f"en.{s}.jsonl", "w") for s in SPLITS}
    try:
        results = pool.map(_make, jobs, chunksize=8) if pool else map(_make, jobs)
        for k, (record, png) in enumerate(tqdm(results, total=images, unit="img",
                                               desc=f"synth {domain}", disable=not progress)):
            (out / "image_file" / record["image_file"]).write_bytes(png)
            files[SPLITS[split_of[k]]].write(json.dumps(record) + "\n")
            _count(stats, record)
    finally:
        for f in files.values():
            f.close()
        if pool:
            pool.shutdown(cancel_futures=True)
    seconds = time.perf_counter() - start
    n = max(stats["instructions"], 1)
    summary = {"version": VERSION, "domain": domain, "seed": seed, "images": images,
               "split_fractions": list(fractions),
               "splits": dict(zip(SPLITS, counts, strict=True)),
               "objects": stats["objects"], "instructions": stats["instructions"],
               "needs_context_share": round(stats["needs_context"] / n, 4),
               "planted": stats["planted"],
               "planted_share": round(sum(stats["planted"].values()) / n, 4),
               "misspelled": stats["misspelled"], "instruction_kinds": stats["kinds"],
               "object_kinds": stats["object_kinds"], "kinds": list(KINDS)}
    (out / "synth.json").write_text(json.dumps(summary, indent=2) + "\n")
    return {**summary, "seconds": round(seconds, 3), "out": os.fspath(out)}


def _count(stats: dict, record: dict) -> None:
    for obj in record["objects"]:
        stats["objects"] += 1
        stats["object_kinds"][obj["kind"]] += 1
        for info in obj["instruction_info"]:
            stats["instructions"] += 1
            stats["needs_context"] += info["needs_context"]
            stats["misspelled"] += info["misspelled"]
            if info["planted"]:
                stats["planted"][info["planted"]] += 1
            for kind in info["kinds"]:
                stats["kinds"][kind] = stats["kinds"].get(kind, 0) + 1
