"""Evaluate and select: which checkpoint a run reports.

The paper's protocol picks the step of best per-pair validation accuracy. A viewer's user sees
the best box of a scene instead, and the two can disagree (docs/experiment-log.md,
"Relation heads"): `--select top1` picks the step whose best box over each validation scene's
detector regions is most often the target.
"""

from __future__ import annotations

import sys

import numpy as np

from ..data.dataset import MLUFIDataset
from ..data.spelling import SpellingFix
from ..model.checkpoint import BEST_DIR
from ..model.model import TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer
from ..scoring.evaluate import confusion, predict
from ..scoring.referring import score_scenes, summarize
from ..scoring.scorer import Scorer
from .run_folder import Run

UNSELECTED = {"accuracy": -1.0}


def selection(select: str | None) -> str:
    """The figure a run selects on: --select, or the paper's per-pair accuracy."""
    return select or "pair"


def validation_top1(model: TargetDependentUniter, tokenizer: InstructionTokenizer,
                    dataset: MLUFIDataset, run: Run) -> float:
    """Share of the validation instructions whose best detector region is the target, typos
    mended against the run's lexicon as `tdu eval` reads them."""
    spelling = SpellingFix(run.lexicon, tokenizer.whole_words()) if run.lexicon else None
    scenes = score_scenes(Scorer(model, tokenizer, spelling=spelling), dataset,
                          split="validation", checkpoint=str(run.out), progress=False,
                          boxes=False)
    return summarize(scenes)["all"]["detector"]


def evaluate_and_select(model: TargetDependentUniter, tokenizer: InstructionTokenizer,
                        datasets: dict[str, MLUFIDataset], run: Run, step: int, best: dict,
                        extra: dict, select: str | None = None) -> dict:
    """Evaluate validation and test, log both, and keep the test figure at the best validation
    figure (`selection(select)`): a better step is saved as OUT/best and becomes the returned
    `best`."""
    select = selection(select)
    results = {}
    for split in ("validation", "test"):
        ds = datasets[split]
        probs = predict(model, ds)
        labels = np.array([s.label for s in ds.samples])
        results[split] = confusion(labels, probs > 0.5)
        if split == "validation" and select == "top1":
            results[split]["top1"] = validation_top1(model, tokenizer, ds, run)
        run.log({"step": step, "split": split, **results[split]})
    value = results["validation"]["top1" if select == "top1" else "accuracy"]
    if value > best.get("value", best["accuracy"]):
        best = {"step": step, "accuracy": results["validation"]["accuracy"],
                "test_accuracy": results["test"]["accuracy"], "test": results["test"],
                "selected_by": select, "value": value}
        run.save(BEST_DIR, model, tokenizer, extra={**extra, "step": step, "validation":
                                                   results["validation"], "test": results["test"]})
    if run.rank == 0:
        figure = "top-1" if select == "top1" else "accuracy"
        print(f"step {step}: validation {results['validation']['accuracy']:.4f}"
              + (f" (top-1 {value:.4f})" if select == "top1" else "")
              + f", test {results['test']['accuracy']:.4f} (best validation {figure} "
              f"{best['value']:.4f} at step {best['step']})", file=sys.stderr)
    return best


def reselect(best: dict, select: str | None) -> bool:
    """Whether a resumed run's best was picked by another figure than the one asked for now
    (runs saved before --select picked by the pair accuracy)."""
    return best.get("selected_by", "pair") != selection(select)
