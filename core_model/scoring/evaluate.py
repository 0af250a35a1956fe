"""The paper's evaluation: accuracy at p > 0.5, the Table IV confusion matrix, and a breakdown
by instruction kind and by what the candidate is; and two models' predictions compared pair by
pair (the predictions file itself is core_model/scoring/predictions.py)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import torch

from ..data.pfnpic import ImageRecord
from ..data.samples import Sample, region_owners
from .calibration import probabilities
from .predictions import Prediction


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


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar test: the chance of a split of the discordant samples at least
    this uneven if both models were equally accurate (a binomial with p = 1/2)."""
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)


def paired_comparison(a: list[Prediction], b: list[Prediction]) -> dict:
    """Two models' predictions on the same samples: accuracy of each, the samples only one of
    them gets right, overall and per instruction kind, and McNemar's p. Pairing cancels the
    variance of the test set, so it resolves differences that separate test runs cannot."""
    by_id = {r.id: r for r in b}
    ids_a = [r.id for r in a]
    if len(by_id) != len(b) or len(set(ids_a)) != len(a):
        raise ValueError("a predictions file lists some sample twice")
    missing, extra = set(ids_a) - by_id.keys(), by_id.keys() - set(ids_a)
    if missing or extra:
        first = sorted(missing or extra)[0]
        raise ValueError(f"the two files do not score the same samples: {len(missing)} only in "
                         f"the first, {len(extra)} only in the second (e.g. {first}); evaluate "
                         f"both on the same --data, --split, --size and --data-seed")
    groups: dict[str, list[int]] = {}
    for ra in a:
        rb = by_id[ra.id]
        if ra.label != rb.label:
            raise ValueError(f"sample {ra.id} has label {ra.label} in the first file and "
                             f"{rb.label} in the second: not the same data")
        right_a, right_b = ra.pred == ra.label, rb.pred == rb.label
        for g in kind_groups(ra.info):
            counts = groups.setdefault(g, [0, 0, 0, 0])  # n, A right, B right, only A right
            counts[0] += 1
            counts[1] += right_a
            counts[2] += right_b
            counts[3] += right_a and not right_b
    out = {}
    for g, (n, right_a, right_b, only_a) in groups.items():
        only_b = only_a - right_a + right_b
        out[g] = {"n": n, "accuracy_a": right_a / n, "accuracy_b": right_b / n,
                  "only_a": only_a, "only_b": only_b, "p": mcnemar_p(only_a, only_b)}
    return out


def format_comparison(groups: dict[str, dict]) -> str:
    lines = [f"  {'instructions':18s} {'n':>6s} {'A':>7s} {'B':>7s} {'only A':>7s} "
             f"{'only B':>7s}  McNemar p"]
    for g, m in sorted(groups.items(), key=lambda kv: (kv[0] != "all", kv[0])):
        lines.append(f"  {g:18s} {m['n']:6d} {100 * m['accuracy_a']:6.2f}% "
                     f"{100 * m['accuracy_b']:6.2f}% {m['only_a']:7d} {m['only_b']:7d}  "
                     f"{m['p']:.3g}")
    return "\n".join(lines)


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
