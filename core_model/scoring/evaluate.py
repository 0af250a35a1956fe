"""The paper's evaluation: accuracy at p > 0.5, the Table IV confusion matrix, and a breakdown
by instruction kind and by what the candidate is (two models compared pair by pair are in
compare.py, the predictions file in predictions.py)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import torch

from ..data.pfnpic import ImageRecord
from ..data.samples import Sample, region_owners
from .calibration import probabilities


def predict(model, dataset, batch_size: int = 64, temperature: float = 1.0) -> np.ndarray:
    """p(target) = softmax(logits / temperature)[:, 1] for every sample of a dataset, in its
    order (the temperature a checkpoint was calibrated with: `temperature_of(meta)`)."""
    return probabilities(predict_logits(model, dataset, batch_size), temperature)


@torch.inference_mode()
def predict_logits(model, dataset, batch_size: int = 64) -> np.ndarray:
    """The two-way logits [N, 2] of every sample of a dataset, in its order."""
    was_training = model.training
    model.eval()
    logits = [model(dataset.collate(idx)).logits.float()
              for idx in dataset.eval_batches(batch_size)]
    model.train(was_training)
    return torch.cat(logits).numpy()


def confusion(labels: np.ndarray, predicted: np.ndarray) -> dict:
    labels, predicted = np.asarray(labels).astype(bool), np.asarray(predicted).astype(bool)
    tp = int((labels & predicted).sum())
    tn = int((~labels & ~predicted).sum())
    fp = int((~labels & predicted).sum())
    fn = int((labels & ~predicted).sum())
    n = tp + tn + fp + fn
    return {"accuracy": (tp + tn) / n if n else float("nan"), "tp": tp, "tn": tn, "fp": fp,
            "fn": fn, "n": n}


def kind_groups(info: dict) -> list[str]:
    """The breakdown groups one instruction falls in (generated data records its kinds)."""
    kinds = set(info.get("kinds") or [])
    if not kinds:
        return ["all"]
    groups = ["all"]
    content = kinds - {"destination", "paraphrase", "casual"}
    if content <= {"attribute"}:
        groups.append("attribute only")
    for k in ("location", "relation"):
        if k in kinds:
            groups.append(k)
    if info.get("needs_context"):
        groups.append("needs context")
    if info.get("misspelled"):
        groups.append("misspelled")
    if info.get("planted"):
        groups.append(f"planted {info['planted']}")
    if info.get("absent"):
        groups.append("absent object")
    return groups


def accuracy_by_kind(samples: Iterable[Sample], probs: np.ndarray) -> dict[str, dict]:
    groups: dict[str, tuple[list[int], list[bool]]] = {}
    for s, p in zip(samples, probs, strict=True):
        for g in kind_groups(s.info):
            labels, preds = groups.setdefault(g, ([], []))
            labels.append(s.label)
            preds.append(bool(p > 0.5))
    return {g: confusion(np.array(lab), np.array(pred)) for g, (lab, pred) in groups.items()}


def candidate_group(sample: Sample, record: ImageRecord) -> str:
    """What the candidate box is: the target, another annotated object (of the target's kind
    or not, where the data names kinds), or background / a part (IoU < 0.5 with every object).
    Negatives of the first kind need the words; the last only objectness."""
    if sample.label == 1:
        return "the target"
    j = int(region_owners(record, np.asarray([sample.cand_box], np.float32))[0])
    if j < 0:
        return "background or part"
    kind = record.objects[j].extra.get("kind")
    if kind is None:
        return "another object"
    target = next(o for o in record.objects if o.index == sample.object_index)
    same = kind == target.extra.get("kind")
    return f"another object, {'same' if same else 'other'} kind"


def accuracy_by_candidate(samples: Iterable[Sample], probs: np.ndarray,
                          records: dict[str, ImageRecord]) -> dict[str, dict]:
    groups: dict[str, list[bool]] = {}
    for s, p in zip(samples, probs, strict=True):
        groups.setdefault(candidate_group(s, records[s.image_file]), []).append(
            bool(p > 0.5) == bool(s.label))
    return {g: {"n": len(v), "accuracy": float(np.mean(v))} for g, v in groups.items()}


def format_report(metrics: dict, by_kind: dict[str, dict],
                  by_candidate: dict[str, dict] | None = None) -> str:
    lines = [f"accuracy {metrics['accuracy']:.4f} on {metrics['n']} samples",
             "confusion matrix (paper Table IV):",
             f"  TP {metrics['tp']:6d}   FN {metrics['fn']:6d}",
             f"  FP {metrics['fp']:6d}   TN {metrics['tn']:6d}",
             "accuracy by instruction kind:"]
    for group, m in sorted(by_kind.items(), key=lambda kv: (kv[0] != "all", kv[0])):
        lines.append(f"  {group:18s} {m['accuracy']:.4f}  (n={m['n']})")
    if by_candidate:
        lines.append("accuracy by what the candidate is:")
        for group, m in sorted(by_candidate.items()):
            lines.append(f"  {group:30s} {m['accuracy']:.4f}  (n={m['n']})")
    return "\n".join(lines)
