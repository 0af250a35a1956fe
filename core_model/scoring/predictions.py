"""The predictions file `tdu eval` writes: one `Prediction` per sample, a JSON object a line.

The viewer, `tdu record` and `tdu compare` read it back, so the record, its outcome, which
outcomes are failures, how far a recomputed p may stray from the file's and the scene's top-1
outcome (is its best box the target?) are defined here once. The on-disk keys and their order are the file format: `to_json` keeps them.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..data.boxes import iou_matrix
from ..data.samples import Sample

OUTCOMES = {(1, 1): "TP", (0, 0): "TN", (0, 1): "FP", (1, 0): "FN"}   # (label, pred)
FAILURES = ("FP", "FN")   # the paper's error analysis (section V-E) studies these
P_TOLERANCE = 1e-3        # a scene's p and the file's agree within this (float32, batching)
TOP1_IOU = 0.5            # the best box finds the target when it overlaps it this much

_NUMBER = (int, float)
_TYPES: dict[str, type | tuple[type, ...]] = {
    "id": str, "split": str, "image_file": str, "instruction": str, "cand_idx": int,
    "cand_box": list, "target_box": list, "iou": _NUMBER, "label": int, "p": _NUMBER,
    "pred": int, "outcome": str, "object_index": int, "instruction_index": int, "info": dict,
    "checkpoint": str}


class PredictionsError(ValueError):
    """A predictions file line that `tdu eval` did not write; names the file and line."""


@dataclass(frozen=True)
class Prediction:
    """One sample as `tdu eval` scored it: the candidate, the truth, p and who computed it."""

    id: str
    split: str
    image_file: str
    instruction: str
    cand_idx: int                   # index into the image's region list
    cand_box: tuple[float, ...]     # xyxy pixels
    target_box: tuple[float, ...]
    iou: float                      # of the candidate with the target
    label: int                      # 1: the candidate is the target
    p: float                        # p(target) the checkpoint gave
    pred: int                       # 1: p > 0.5
    object_index: int
    instruction_index: int
    info: dict[str, Any]            # generated data: kinds, needs_context, planted, ...
    checkpoint: str

    @property
    def outcome(self) -> str:
        return OUTCOMES[(self.label, self.pred)]

    @property
    def is_failure(self) -> bool:
        return self.outcome in FAILURES

    def agrees(self, p: float) -> bool:
        """Whether a p recomputed for this sample is the file's, within P_TOLERANCE; it is not
        when the checkpoint changed since `tdu eval`."""
        return abs(p - self.p) <= P_TOLERANCE

    def to_json(self) -> dict[str, Any]:
        """The file's object: its keys in the order `tdu eval` has always written them."""
        return {"id": self.id, "split": self.split, "image_file": self.image_file,
                "instruction": self.instruction, "cand_idx": self.cand_idx,
                "cand_box": list(self.cand_box), "target_box": list(self.target_box),
                "iou": self.iou, "label": self.label, "p": self.p, "pred": self.pred,
                "outcome": self.outcome, "object_index": self.object_index,
                "instruction_index": self.instruction_index, "info": self.info,
                "checkpoint": self.checkpoint}

    @classmethod
    def from_json(cls, data: Any) -> Prediction:
        """A parsed line (keys it does not know are ignored); ValueError saying what is
        missing or wrong."""
        if not isinstance(data, dict):
            raise ValueError(f"a line must be a JSON object; got {type(data).__name__}")
        missing = [k for k in _TYPES if k not in data]
        if missing:
            raise ValueError(f"lacks {', '.join(missing)}: not a `tdu eval` predictions file")
        wrong = [k for k, t in _TYPES.items() if not isinstance(data[k], t)]
        for k in ("cand_box", "target_box"):
            box = data[k]
            if isinstance(box, list) and (len(box) != 4
                                          or not all(isinstance(v, _NUMBER) for v in box)):
                wrong.append(k)
        if wrong:
            raise ValueError("bad " + ", ".join(f"{k} {data[k]!r}" for k in wrong)
                             + ": not what `tdu eval` writes")
        made = OUTCOMES.get((data["label"], data["pred"]))
        if made is None:
            raise ValueError(f"label {data['label']} and pred {data['pred']} must be 0 or 1")
        if data["outcome"] != made:
            raise ValueError(f"outcome {data['outcome']}, but label {data['label']} and pred "
                             f"{data['pred']} make a {made}")
        fields = {k: data[k] for k in _TYPES if k != "outcome"}
        fields.update(cand_box=tuple(map(float, data["cand_box"])),
                      target_box=tuple(map(float, data["target_box"])),
                      iou=float(data["iou"]), p=float(data["p"]))
        return cls(**fields)


@dataclass(frozen=True)
class Top1:
    """The scene's ranking judged as one answer: which regions share the top p, how much each
    overlaps the target, and whether the scene's best box is the target."""

    best: tuple[int, ...]           # every region with the top p (a tie holds several)
    iou: tuple[float, ...]          # of each with the target's box
    p: float

    @property
    def correct(self) -> bool:
        """Right only when every tied region is the target: a model that cannot tell the
        target from another box has not found it, whatever order the regions come in."""
        return all(v >= TOP1_IOU for v in self.iou)


def top1(probs: Any, boxes: Any, target_box: Any) -> Top1:
    """The top-1 outcome of one (image, instruction) scene: its regions' p [N], their boxes
    [N, 4] and the target's box [4], all in the image's pixels."""
    probs = np.asarray(probs, dtype=np.float64).reshape(-1)
    boxes = np.asarray(boxes, dtype=np.float64)
    target = np.asarray(target_box, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 4 or len(boxes) != len(probs):
        raise ValueError(f"top-1 needs one [4] box per p: got boxes {boxes.shape} for "
                         f"{len(probs)} p")
    if target.shape != (4,):
        raise ValueError(f"the target box is 4 numbers (xyxy); got shape {target.shape}")
    if not len(probs):
        raise ValueError("top-1 of a scene without regions")
    if not np.all(np.isfinite(probs)):
        raise ValueError("top-1 needs finite p for every region")
    best = np.flatnonzero(probs == probs.max())
    ious = iou_matrix(boxes[best], target[None])[:, 0]
    return Top1(best=tuple(int(k) for k in best), iou=tuple(float(v) for v in ious),
                p=float(probs.max()))


def predictions_of(samples: Iterable[Sample], probs: np.ndarray, split: str,
                   checkpoint: str) -> list[Prediction]:
    """The records of a split's samples and the p a checkpoint gave each."""
    return [Prediction(id=s.id, split=split, image_file=s.image_file,
                       instruction=s.instruction, cand_idx=s.cand_idx,
                       cand_box=tuple(s.cand_box), target_box=tuple(s.gt_box), iou=s.iou,
                       label=s.label, p=float(p), pred=int(p > 0.5),
                       object_index=s.object_index, instruction_index=s.instruction_index,
                       info=s.info, checkpoint=checkpoint)
            for s, p in zip(samples, probs, strict=True)]


def write_json_lines(path: str | Path, records: Iterable[Any]) -> None:
    """Each record's to_json() a line, all lines or none: a crash leaves only the .tmp file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w") as f:
        for r in records:
            f.write(json.dumps(r.to_json()) + "\n")
    tmp.replace(path)


def write_predictions(path: str | Path, predictions: Iterable[Prediction]) -> None:
    write_json_lines(path, predictions)


def read_predictions(path: str | Path) -> list[Prediction]:
    """Every line of a predictions file; PredictionsError naming the first bad line."""
    out = []
    with open(path) as f:
        for number, text in enumerate(f, 1):
            if not text.strip():
                continue
            try:
                out.append(Prediction.from_json(json.loads(text)))
            except json.JSONDecodeError as exc:
                raise PredictionsError(f"{path} line {number}: not JSON ({exc.msg} at column "
                                       f"{exc.colno})") from exc
            except ValueError as exc:
                raise PredictionsError(f"{path} line {number}: {exc}") from exc
    return out
