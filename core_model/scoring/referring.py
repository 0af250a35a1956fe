"""The referring (top-1) metric: for each (image, instruction) of a split, is the best box the
model picks over every candidate of the image the target? What a user of the viewer sees.

The paper's metric (evaluate.py) asks, of a candidate and one random negative, whether each p
is on the right side of 0.5; several regions of one scene may pass 0.5, so it hides a model
that cannot tell the target from its look-alikes. Here each scene is judged once, by
predictions.py's `top1` rule (right when the argmax region overlaps the target's box with IoU
>= TOP1_IOU; a tie is right only if every tied region is; for an instruction naming an object
the scene lacks, info "absent", right when no region passes 0.5), on two candidate sets:
- "detector": the simulated detector's regions the dataset scores (the realistic case);
- "boxes": the annotated object boxes, one per object, right when the argmax is the target's
  own box. A model reading precomputed features has none for these boxes: None there.
It also counts the regions above 0.5 of each scene, which the paper's metric rewards, and keeps
every candidate's logits, so `tdu record` can draw a failure's scene without scoring it again.

Cost: one `Scorer.prepare` per image and candidate set (the region encoder over its regions)
and one `Scorer.score` per (image, instruction) and set: N candidate sequences of
text + 1 + N positions for an image of N regions. The paper's metric forwards two sequences
per instruction, so this is about (N + M) / 2 times its transformer work for N detector
regions and M objects. Every region is context here, as in the viewer, whatever
context_fraction the dataset was built with.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ..data.dataset import MLUFIDataset
from ..data.samples import Sample
from ..data.synth.semantics import EXTREMES
from .compare import A_ONLY, B_ONLY, BOTH_RIGHT, BOTH_WRONG, PAIR_CELLS, CellCounts, sorted_groups
from .evaluate import kind_groups
from .predictions import top1, write_json_lines
from .scorer import Scorer

CANDIDATE_SETS = ("detector", "boxes")   # the detector's regions; the annotated object boxes
SET_NAMES = {"detector": "detector regions", "boxes": "annotated boxes"}


@dataclass(frozen=True)
class SetOutcome:
    """One scene's top-1 on one candidate set."""

    right: bool
    best: tuple[int, ...]   # the regions with the top p (a tie holds several)
    p: float                # the top p
    above_half: int         # regions with p > 0.5
    logits: tuple[tuple[float, float], ...] | None = None   # every candidate's, rounded to
    #                         1e-5: `tdu record` draws a failure's scene from them unscored


@dataclass(frozen=True)
class ReferringScene:
    """One (image, instruction) of a split, judged as one answer per candidate set."""

    id: str                 # the sample ids' common prefix: image stem, object, instruction
    split: str
    image_file: str
    instruction: str
    object_index: int
    instruction_index: int
    domain: str
    info: dict[str, Any]
    checkpoint: str
    detector: SetOutcome
    boxes: SetOutcome | None   # None: the model cannot score boxes it has no features for

    def outcome(self, candidates: str) -> SetOutcome | None:
        if candidates not in CANDIDATE_SETS:
            raise ValueError(f"candidate set {candidates!r}; one of {', '.join(CANDIDATE_SETS)}")
        return getattr(self, candidates)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["kind"] = "top1"   # what `tdu compare` recognises a top-1 file by
        return data

    @classmethod
    def from_json(cls, data: Any) -> ReferringScene:
        """A parsed line; ValueError saying what is wrong."""
        if not isinstance(data, dict) or data.get("kind") != "top1":
            raise ValueError("not a top-1 record (`tdu eval --top1-out` writes them)")
        try:
            fields = {k: data[k] for k in cls.__dataclass_fields__}
            for name in CANDIDATE_SETS:
                if fields[name] is not None:
                    o = fields[name]
                    logits = o.get("logits")   # files written before they were kept lack them
                    fields[name] = SetOutcome(
                        right=bool(o["right"]), best=tuple(o["best"]), p=float(o["p"]),
                        above_half=int(o["above_half"]),
                        logits=None if logits is None else tuple(map(tuple, logits)))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"a top-1 record lacks or mistypes {exc}") from exc
        return cls(**fields)


def referring_groups(info: dict) -> list[str]:
    """`kind_groups`, plus two the paper's breakdown does not split out: extremes ("the
    leftmost", a kind of relation) and instructions that name a destination."""
    groups = kind_groups(info)
    relation = info.get("relation")
    if isinstance(relation, dict) and relation.get("type") in EXTREMES:
        groups.append("extreme")
    if "destination" in (info.get("kinds") or []):
        groups.append("destination")
    return groups


def _outcome(probs: np.ndarray, right: bool, best: tuple[int, ...],
             logits: np.ndarray | None) -> SetOutcome:
    kept = (None if logits is None else
            tuple((round(float(a), 5), round(float(b), 5)) for a, b in np.asarray(logits)))
    return SetOutcome(right=right, best=best, p=float(probs.max()),
                      above_half=int((probs > 0.5).sum()), logits=kept)


def detector_outcome(probs: np.ndarray, boxes: np.ndarray, target_box: Any,
                     absent: bool = False, logits: np.ndarray | None = None) -> SetOutcome:
    """Top-1 on the detector's regions: `top1`'s IoU rule, or none above 0.5 (`absent`)."""
    t = top1(probs, boxes, target_box)
    probs = np.asarray(probs, np.float64)
    return _outcome(probs, bool(probs.max() <= 0.5) if absent else t.correct, t.best, logits)


def box_outcome(probs: np.ndarray, target: int, absent: bool = False,
                logits: np.ndarray | None = None) -> SetOutcome:
    """Top-1 on the annotated boxes: right when the argmax is the target's own box alone, or
    none above 0.5 (`absent`)."""
    probs = np.asarray(probs, np.float64).reshape(-1)
    if not 0 <= target < len(probs):
        raise IndexError(f"target box {target} of {len(probs)} annotated boxes")
    best = tuple(int(k) for k in np.flatnonzero(probs == probs.max()))
    return _outcome(probs, bool(probs.max() <= 0.5) if absent else best == (target,), best,
                    logits)


def score_scenes(scorer: Scorer, dataset: MLUFIDataset, *, split: str, checkpoint: str,
                 progress: bool = True, boxes: bool = True) -> list[ReferringScene]:
    """Every (image, object, instruction) of the dataset's samples, read off its positive (a
    pair's negative may carry another text: a place swap), scored on both candidate sets (the
    annotated boxes only with `boxes`), an image's regions prepared once (cost: the module
    docstring)."""
    pairs: dict[str, dict[tuple[int, int], Sample]] = {}
    for s in dataset.samples:
        if s.label == 1 or s.info.get("absent"):   # the pair's first sample: its positive
            pairs.setdefault(s.image_file, {}).setdefault((s.object_index,
                                                           s.instruction_index), s)
    boxes_too = boxes and dataset.config.region_features != "precomputed"
    out = []
    bar = tqdm(total=sum(map(len, pairs.values())), desc=f"top-1 {split}", disable=not progress,
               leave=False)
    for name, by_pair in pairs.items():
        record = dataset.records[name]
        scene = dataset.scene(name)
        detector = scorer.prepare(scene)
        annotated = scorer.prepare(dataset.object_scene(name, scene.image)) if boxes_too else None
        position = {o.index: k for k, o in enumerate(record.objects)}
        for sample in by_pair.values():
            det = scorer.score(detector, sample.instruction)
            absent = bool(sample.info.get("absent"))
            if annotated is not None:
                on_boxes = scorer.score(annotated, sample.instruction)
                box = box_outcome(on_boxes.probs, position[sample.object_index], absent,
                                  on_boxes.logits)
            else:
                box = None
            out.append(ReferringScene(
                id=sample.id.rsplit("-r", 1)[0], split=split, image_file=name,
                instruction=sample.instruction, object_index=sample.object_index,
                instruction_index=sample.instruction_index,
                domain=record.extra.get("domain") or dataset.domain, info=sample.info,
                checkpoint=checkpoint,
                detector=detector_outcome(det.probs, scene.boxes, sample.gt_box, absent,
                                          det.logits),
                boxes=box))
            bar.update()
    bar.close()
    return out


def summarize(scenes: Iterable[ReferringScene]) -> dict[str, dict[str, Any]]:
    """Per group (`referring_groups`, and "domain X" where the scenes hold several domains):
    n, top-1 accuracy on each candidate set and the mean regions above 0.5 (None where a set
    was not scored)."""
    scenes = list(scenes)
    several = len({s.domain for s in scenes}) > 1
    members: dict[str, list[ReferringScene]] = {}
    for s in scenes:
        for g in referring_groups(s.info) + ([f"domain {s.domain}"] if several else []):
            members.setdefault(g, []).append(s)
    summary = {}
    for g, group in members.items():
        row: dict[str, Any] = {"n": len(group)}
        for name in CANDIDATE_SETS:
            outcomes = [s.outcome(name) for s in group]
            scored = None not in outcomes
            row[name] = float(np.mean([o.right for o in outcomes])) if scored else None
            row[f"{name}_above_half"] = (float(np.mean([o.above_half for o in outcomes]))
                                         if scored else None)
        summary[g] = row
    return summary


def format_summary(summary: dict[str, dict[str, Any]]) -> str:
    """The table `tdu eval` prints under the paper's metric."""
    def cell(v: float | None, percent: bool) -> str:
        return "    n/a" if v is None else f"{100 * v:6.2f}%" if percent else f"{v:7.2f}"

    lines = ["top-1 (the best box over all candidates is the target; IoU >= 0.5):",
             f"  {'instructions':18s} {'n':>6s} {'detector':>8s} {'boxes':>8s} "
             f"{'>0.5 det':>8s} {'>0.5 box':>8s}"]
    for g, m in sorted_groups(summary):
        lines.append(f"  {g:18s} {m['n']:6d}  {cell(m['detector'], True)}  "
                     f"{cell(m['boxes'], True)}  {cell(m['detector_above_half'], False)}  "
                     f"{cell(m['boxes_above_half'], False)}")
    lines.append("  detector: the simulated detector's regions; boxes: the annotated object "
                 "boxes; >0.5: regions above p 0.5 per instruction (mean)")
    return "\n".join(lines)


def write_scenes(path: str | Path, scenes: Iterable[ReferringScene]) -> None:
    write_json_lines(path, scenes)


def is_top1_file(path: str | Path) -> bool:
    """Whether a JSON lines file holds top-1 records (its first line says so)."""
    with open(path) as f:
        for text in f:
            if text.strip():
                try:
                    first = json.loads(text)
                except json.JSONDecodeError:
                    return False
                return isinstance(first, dict) and first.get("kind") == "top1"
    return False


def read_scenes(path: str | Path) -> list[ReferringScene]:
    """Every line of a top-1 file; ValueError naming the first bad line."""
    out = []
    with open(path) as f:
        for number, text in enumerate(f, 1):
            if text.strip():
                try:
                    out.append(ReferringScene.from_json(json.loads(text)))
                except (json.JSONDecodeError, ValueError) as exc:
                    raise ValueError(f"{path} line {number}: {exc}") from exc
    return out


def paired_top1(a: list[ReferringScene], b: list[ReferringScene]) -> dict[str, dict]:
    """Two models' top-1 on the same scenes, per candidate set both scored: the cells and
    McNemar's p overall and per group (compare.py's counts), {set: {group: ...}}."""
    by_id = {s.id: s for s in b}
    if len(by_id) != len(b) or len({s.id for s in a}) != len(a):
        raise ValueError("a top-1 file lists some scene twice")
    if by_id.keys() != {s.id for s in a}:
        only_a = len({s.id for s in a} - by_id.keys())
        raise ValueError(f"the two top-1 files do not score the same scenes ({only_a} only in "
                         f"the first, {len(by_id.keys() - {s.id for s in a})} only in the "
                         f"second); evaluate both on the same --data, --split, --size and "
                         f"--data-seed")
    out = {}
    for name in CANDIDATE_SETS:
        pairs = [(s.outcome(name), by_id[s.id].outcome(name), s) for s in a]
        if any(x is None or y is None for x, y, _ in pairs):
            continue
        groups: dict[str, dict[str, int]] = {}
        for x, y, s in pairs:
            cell = (BOTH_RIGHT if x.right and y.right else A_ONLY if x.right
                    else B_ONLY if y.right else BOTH_WRONG)
            for g in referring_groups(s.info):
                groups.setdefault(g, dict.fromkeys(PAIR_CELLS, 0))[cell] += 1
        out[name] = {g: CellCounts(c).as_json() for g, c in groups.items()}
    return out
