"""Evaluate and select: the paper's protocol for which checkpoint a run reports."""

from __future__ import annotations

import sys

import numpy as np

from ..data.dataset import MLUFIDataset
from ..model.checkpoint import BEST_DIR
from ..model.model import TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer
from ..scoring.evaluate import confusion, predict
from .run_folder import Run


def evaluate_and_select(model: TargetDependentUniter, tokenizer: InstructionTokenizer,
                        datasets: dict[str, MLUFIDataset], run: Run, step: int, best: dict,
                        extra: dict) -> dict:
    """Evaluate validation and test, log both, and keep the test figure at the best validation
    accuracy: a better step is saved as OUT/best and becomes the returned `best`."""
    results = {}
    for split in ("validation", "test"):
        ds = datasets[split]
        probs = predict(model, ds)
        labels = np.array([s.label for s in ds.samples])
        results[split] = confusion(labels, probs > 0.5)
        run.log({"step": step, "split": split, **results[split]})
    if results["validation"]["accuracy"] > best["accuracy"]:
        best = {"step": step, "accuracy": results["validation"]["accuracy"],
                "test_accuracy": results["test"]["accuracy"], "test": results["test"]}
        run.save(BEST_DIR, model, tokenizer, extra={**extra, "step": step, "validation":
                                                   results["validation"], "test": results["test"]})
    if run.rank == 0:
        print(f"step {step}: validation {results['validation']['accuracy']:.4f}, test "
              f"{results['test']['accuracy']:.4f} (best validation {best['accuracy']:.4f} at step "
              f"{best['step']})", file=sys.stderr)
    return best
