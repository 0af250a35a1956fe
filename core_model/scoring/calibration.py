"""Temperature scaling (Guo et al., 2017) and the reliability of p(target): one scalar T > 0
divides a checkpoint's logits, fitted by the NLL of a held-out split, so p can be read as a
frequency. Dividing both logits by T keeps their order: every argmax, p > 0.5 decision and ranking
of candidates stays as it was; only how sure p says it is changes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

ECE_BINS = 15   # equal-width confidence bins, as Guo et al. report ECE


def margins(logits: np.ndarray) -> np.ndarray:
    """logit(target) - logit(other) per pair, exact in float64: what p is a monotone function of,
    at every temperature."""
    logits = np.asarray(logits)
    if logits.ndim != 2 or logits.shape[1] != 2:
        raise ValueError(f"expected per-pair logits of shape [N, 2], got {list(logits.shape)}")
    return logits[:, 1].astype(np.float64) - logits[:, 0].astype(np.float64)


def probabilities(logits: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """p(target) = softmax(logits / T)[:, 1], as the sigmoid of the margin over T in float64, so
    p is monotone in the margin and p > 0.5 exactly where logit(target) wins."""
    check_temperature(temperature)
    return torch.sigmoid(torch.from_numpy(margins(logits)) / temperature).numpy()


def check_temperature(temperature: float) -> float:
    if isinstance(temperature, bool) or not isinstance(temperature, (int, float)) \
            or not math.isfinite(temperature) or temperature <= 0:
        raise ValueError(f"a temperature is a finite number > 0, not {temperature!r}")
    return float(temperature)


def nll(logits: np.ndarray, labels: np.ndarray, temperature: float = 1.0) -> float:
    """Mean negative log-likelihood of the labels under softmax(logits / T)."""
    z, y = _tensors(logits, labels)
    return float(F.cross_entropy(z / check_temperature(temperature), y))


def fit_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """The T minimising the NLL of `labels` under softmax(logits / T): L-BFGS on log T (the NLL
    is smooth in it, and T stays positive), from T = 1. The NLL is convex in 1 / T; it has a
    minimum at a finite T > 0 only when some pair is wrong and the margins side with the labels
    on average: otherwise the split says nothing about T, and this says so."""
    z, y = _tensors(logits, labels)
    signed = (z[:, 1] - z[:, 0]) * (2 * y - 1)    # > 0: the pair is right
    if not (signed < 0).any():
        raise ValueError("no pair of the split is wrong: its NLL keeps falling as T -> 0, so it "
                         "cannot calibrate this model (use a larger split)")
    if signed.mean() <= 0:
        raise ValueError("the split's logits side with the labels no better than chance: its "
                         "NLL keeps falling as T -> infinity, so it cannot calibrate this model")
    log_t = torch.zeros((), dtype=torch.float64, requires_grad=True)
    optimizer = torch.optim.LBFGS([log_t], lr=1.0, max_iter=200, tolerance_grad=1e-10,
                                  tolerance_change=1e-12, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        loss = F.cross_entropy(z / log_t.exp(), y)
        loss.backward()
        return loss

    optimizer.step(closure)
    return float(log_t.detach().exp())


def _tensors(logits: np.ndarray, labels: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    z = torch.from_numpy(np.asarray(logits, dtype=np.float64))
    y = np.asarray(labels)
    if z.ndim != 2 or z.shape[1] != 2 or y.shape != (z.shape[0],):
        raise ValueError(f"expected logits [N, 2] and labels [N], got {list(z.shape)} and "
                         f"{list(y.shape)}")
    if len(y) == 0:
        raise ValueError("no samples to fit a temperature on")
    if not torch.isfinite(z).all():
        raise ValueError("the logits hold inf or nan")
    if not np.isin(y, (0, 1)).all():
        raise ValueError("labels are 0 or 1")
    return z, torch.from_numpy(y.astype(np.int64))


@dataclass(frozen=True)
class Reliability:
    """Per-pair decisions binned by their confidence max(p, 1 - p): bin k holds the confidences
    in (edges[k], edges[k + 1]]. accuracy and confidence are nan in an empty bin."""

    edges: np.ndarray        # [B + 1] 0 .. 1
    counts: np.ndarray       # [B]
    accuracy: np.ndarray     # [B] the fraction of the bin's decisions that are right
    confidence: np.ndarray   # [B] the bin's mean confidence
    ece: float               # sum over bins of count / N * |accuracy - confidence|


def confidence_bins(probs: np.ndarray, bins: int = ECE_BINS) -> np.ndarray:
    """The bin index per p of its decision's confidence max(p, 1 - p): bin k holds (k / bins,
    (k + 1) / bins]. One rule for `reliability` and for the viewer's bin filter, so a filtered
    bin lists exactly the samples the diagram counts in it."""
    p = np.asarray(probs, dtype=np.float64)
    if not np.isfinite(p).all() or (p < 0).any() or (p > 1).any():
        raise ValueError("probabilities lie in [0, 1]")
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise ValueError(f"bins is a count >= 1, not {bins!r}")
    confidence = np.where(p > 0.5, p, 1 - p)
    return np.clip(np.ceil(confidence * bins).astype(int) - 1, 0, bins - 1)


def reliability(probs: np.ndarray, labels: np.ndarray, bins: int = ECE_BINS) -> Reliability:
    """Expected calibration error over `bins` equal-width bins of confidence (Guo et al.): the
    decision is p > 0.5, its confidence max(p, 1 - p), so only the bins above 0.5 fill."""
    p, y = np.asarray(probs, dtype=np.float64), np.asarray(labels)
    if p.ndim != 1 or y.shape != p.shape or len(p) == 0:
        raise ValueError(f"expected probabilities [N] and labels [N], N > 0; got "
                         f"{list(p.shape)} and {list(y.shape)}")
    index = confidence_bins(p, bins)
    predicted = p > 0.5
    confidence = np.where(predicted, p, 1 - p)
    correct = predicted == y.astype(bool)
    counts = np.bincount(index, minlength=bins)
    with np.errstate(invalid="ignore"):
        accuracy = np.bincount(index, weights=correct, minlength=bins) / counts
        mean_conf = np.bincount(index, weights=confidence, minlength=bins) / counts
    filled = counts > 0
    ece = float(np.sum(counts[filled] / len(p) * np.abs(accuracy[filled] - mean_conf[filled])))
    return Reliability(np.linspace(0, 1, bins + 1), counts, accuracy, mean_conf, ece)
