"""How often the suggested category matches the known cause of a failure.

The reference is the person's label where a label store has one, else the cause the generator
planted (`info["planted"]` of `tdu synth` data). Failures with neither are counted in their own
row ("none") but not in the agreement.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from tqdm import tqdm

from core_model.data.dataset import MLUFIDataset
from core_model.scoring.predictions import Prediction
from core_model.scoring.scorer import Scorer

from .labels import LabelKey, LabelStore
from .source import cases, select
from .suggest import CATEGORIES, suggest

NONE = "none"


@dataclass
class Agreement:
    table: dict[str, dict[str, int]] = field(default_factory=dict)  # reference -> suggested -> n

    def add(self, reference: str | None, suggested: str) -> None:
        row = self.table.setdefault(reference or NONE, dict.fromkeys(CATEGORIES, 0))
        row[suggested] += 1

    @property
    def total(self) -> int:
        return sum(sum(row.values()) for ref, row in self.table.items() if ref != NONE)

    @property
    def agreed(self) -> int:
        return sum(row.get(ref, 0) for ref, row in self.table.items() if ref != NONE)

    @property
    def rate(self) -> float:
        return self.agreed / self.total if self.total else float("nan")

    def format(self) -> str:
        refs = [c for c in CATEGORIES if c in self.table] + ([NONE] if NONE in self.table else [])
        lines = [f"suggestion agrees with the reference on {self.agreed} of {self.total} "
                 f"failures ({100 * self.rate:.1f} %)",
                 "rows: reference (label, else planted cause); columns: suggested",
                 f"{'':10s}" + "".join(f"{c:>6s}" for c in CATEGORIES) + f"{'n':>6s}{'agree':>8s}"]
        for ref in refs:
            row = self.table[ref]
            n = sum(row.values())
            share = f"{100 * row[ref] / n:7.1f}%" if ref != NONE and n else f"{'':8s}"
            lines.append(f"{ref:10s}" + "".join(f"{row[c]:6d}" for c in CATEGORIES)
                         + f"{n:6d}{share}")
        return "\n".join(lines)


def measure(scorer: Scorer, dataset: MLUFIDataset, predictions: Iterable[Prediction], *,
            labels: LabelStore | None = None,
            key: Callable[[Prediction], LabelKey] | None = None,
            progress: bool = True) -> Agreement:
    """Score each failure's scene, suggest, and compare with its reference."""
    failures = select(list(predictions), "failures")
    result = Agreement()
    for case in tqdm(cases(dataset, failures), total=len(failures), desc="suggesting",
                     disable=not progress):
        pred = case.prediction
        scores = scorer.score(scorer.prepare(case.scene), pred.instruction)
        first = suggest(pred, case.scene.boxes, scores.probs, scores.encoding,
                        case.gt_boxes)[0]
        label = labels.get(key(pred)) if labels is not None and key is not None else None
        result.add(label.category if label else pred.info.get("planted"),
                   first.category)
    return result
