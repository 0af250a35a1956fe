"""Which predictions a tab steps through: a confusion cell (or, comparing two checkpoints, a
comparison cell) AND a confidence bin AND an instruction kind AND, with a SceneIndex, the
scene's top-1 outcome and the suggested category AND, on the labelling page, the saved label
AND a range of p ("any" for each); an order; a position.

Pure list logic over `tdu eval` records, so the dataset page's navigation is tested without a
browser. Each tab owns one Browser; the records themselves are shared and never changed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from core_model.scoring.calibration import ECE_BINS, Reliability, confidence_bins
from core_model.scoring.compare import PAIR_CELLS, Comparison
from core_model.scoring.evaluate import kind_groups
from core_model.scoring.predictions import FAILURES, Prediction
from recordings.suggest import CATEGORIES

from .scene_index import Facts, SceneIndex

CELLS = ("all", "TP", "TN", "FP", "FN", "failures")   # failures: FP and FN (section V-E)
FAILURE_CELLS = ("failures", *FAILURES)
COMPARE_CELLS = ("all", *PAIR_CELLS)
ANY = "any"     # no filter
TOP1 = (ANY, "right", "wrong")
SUGGESTED = (ANY, *CATEGORIES)
UNLABELLED = "unlabelled"
LABELS = (ANY, UNLABELLED, *CATEGORIES)
SORTS: dict[str, Callable[[Prediction], float] | None] = {
    "file order": None,
    "p ascending": lambda r: r.p,
    "p descending": lambda r: -r.p,
    "confidence ascending (least sure first)": lambda r: max(r.p, 1 - r.p),
    "confidence descending (surest first)": lambda r: -max(r.p, 1 - r.p),
}
# orders read off the SceneIndex, offered where a page has one
INDEX_SORTS: dict[str, Callable[[Facts], float]] = {
    "margin ascending (most beaten first)": lambda f: f.margin,
}


class BrowseError(ValueError):
    """A request the browser refuses (unknown id, empty cell); the position stays."""


def in_cell(record: Prediction, cell: str, pair_cells: Mapping[str, str] | None = None) -> bool:
    """Whether a record is in a cell; the comparison cells need each id's (pair_cells)."""
    if cell == "all":
        return True
    if cell == "failures":
        return record.is_failure
    if cell in PAIR_CELLS:
        return pair_cells[record.id] == cell
    return record.outcome == cell


def bin_range(k: int, bins: int = ECE_BINS) -> str:
    return f"{k / bins:.2f}-{(k + 1) / bins:.2f}"


def bin_labels(rel: Reliability) -> dict[str, int | None]:
    """The bin dropdown: "any", then each filled bin with its count and accuracy."""
    bins = len(rel.counts)
    return {ANY: None} | {
        f"{bin_range(k, bins)}: {rel.counts[k]} sample{'s' if rel.counts[k] != 1 else ''}, "
        f"accuracy {rel.accuracy[k]:.2f}": int(k) for k in np.flatnonzero(rel.counts)}


@dataclass(frozen=True)
class Filters:
    """Every filter of a view; a sample is shown when it passes all of them (AND)."""

    cell: str
    bin: int | None = None
    kind: str = ANY
    top1: str = ANY
    category: str = ANY
    label: str = ANY
    p_range: tuple[float, float] = (0.0, 1.0)

    def describe(self) -> str:
        """The filters in words, e.g. "FP, confidence 0.93-1.00, kind location"."""
        lo, hi = self.p_range
        return ", ".join(
            [self.cell] + ([] if self.bin is None else [f"confidence {bin_range(self.bin)}"])
            + ([] if self.kind == ANY else [f"kind {self.kind}"])
            + ([] if self.top1 == ANY else [f"top-1 {self.top1}"])
            + ([] if self.category == ANY else [f"suggested {self.category}"])
            + ([] if self.label == ANY else [f"label {self.label}"])
            + ([] if self.p_range == (0.0, 1.0) else [f"p {lo:.2f}-{hi:.2f}"]))


class Browser:
    """A filtered, sorted view of the predictions and the position in it. With `pair_cells`
    (each sample id's comparison cell) it also offers the comparison cells; with `index` the
    top-1, suggestion and margin filters and sort; with `label_of` (a sample's saved category,
    None when unlabelled) the label filter."""

    def __init__(self, predictions: Sequence[Prediction], cells: Sequence[str] = CELLS,
                 pair_cells: Mapping[str, str] | None = None, *,
                 index: SceneIndex | None = None,
                 label_of: Callable[[Prediction], str | None] | None = None):
        known = CELLS + PAIR_CELLS if pair_cells is not None else CELLS
        unknown = set(cells) - set(known)
        if unknown:
            raise ValueError(f"unknown cells {sorted(unknown)}: use some of {', '.join(known)}")
        self.predictions, self.pair_cells, self.known = predictions, pair_cells, known
        self.index, self.label_of = index, label_of
        self.labels: dict[str, str | None] = {}
        self.cells = tuple(c for c in cells if self.count(c))
        if not self.cells:
            raise BrowseError(f"no predictions in {' or '.join(cells)}")
        self.bin_of = confidence_bins(np.array([r.p for r in predictions]))
        self.kinds_of = [[g for g in kind_groups(r.info) if g != "all"] for r in predictions]
        self.kinds = tuple(sorted({k for ks in self.kinds_of for k in ks}))
        self.view, self.sort = Filters(self.cells[0]), "file order"
        # (scored, scenes) when the view was made from an index part-way; `refresh` redoes it
        self.partial: tuple[int, int] | None = None
        self.order = self._ordered(self.view, self.sort)
        self.pos = 0

    @property
    def sorts(self) -> list[str]:
        """The orders this browser offers."""
        return list(SORTS) + (list(INDEX_SORTS) if self.index is not None else [])

    @property
    def cell(self) -> str:
        return self.view.cell

    @property
    def bin(self) -> int | None:
        return self.view.bin

    @property
    def kind(self) -> str:
        return self.view.kind

    def count(self, cell: str) -> int:
        return sum(in_cell(r, cell, self.pair_cells) for r in self.predictions)

    def _facts(self, what: str) -> list[Facts | None]:
        """The index's facts of every sample, None for those of scenes not scored yet."""
        if self.index is None:
            raise BrowseError(f"{what} needs every scene's scores, which this page does not "
                              f"compute")
        return self.index.facts

    def _passes(self, i: int, f: Filters, facts: list[Facts | None] | None) -> bool:
        """Whether sample i passes every filter; the top-1 and suggestion filters pass only
        samples whose scene the index has scored."""
        r = self.predictions[i]
        lo, hi = f.p_range
        if not (in_cell(r, f.cell, self.pair_cells) and (f.bin is None or self.bin_of[i] == f.bin)
                and (f.kind == ANY or f.kind in self.kinds_of[i]) and lo <= r.p <= hi):
            return False
        if f.top1 != ANY and (facts[i] is None or facts[i].right != (f.top1 == "right")):
            return False
        if f.category != ANY and (facts[i] is None or facts[i].category != f.category):
            return False
        label = self.labels.get(r.id)
        return f.label == ANY or label == (None if f.label == UNLABELLED else f.label)

    def _ordered(self, f: Filters, sort: str) -> list[int]:
        if sort not in SORTS and sort not in INDEX_SORTS:
            raise BrowseError(f"unknown order {sort!r}: use one of {', '.join(self.sorts)}")
        facts = None
        if f.top1 != ANY:
            facts = self._facts("the top-1 filter")
        if f.category != ANY:
            facts = self._facts("the suggestion filter")
        chosen = [i for i in range(len(self.predictions)) if self._passes(i, f, facts)]
        if sort in INDEX_SORTS:    # samples of scenes not scored yet come last
            facts, key = self._facts(f"the order {sort!r}"), INDEX_SORTS[sort]
            return sorted(chosen, key=lambda i: (facts[i] is None,
                                                 0.0 if facts[i] is None else key(facts[i])))
        key = SORTS[sort]
        return chosen if key is None else sorted(chosen, key=lambda i: key(self.predictions[i]))

    def _scored(self, view: Filters, sort: str) -> tuple[int, int] | None:
        """(scenes scored, scenes) when the view reads an index that is not done, else None."""
        uses = view.top1 != ANY or view.category != ANY or sort in INDEX_SORTS
        index = self.index
        if not uses or index is None or index.complete:
            return None
        return index.done, index.total

    @staticmethod
    def _describe(view: Filters, scored: tuple[int, int] | None) -> str:
        return view.describe() + ("" if scored is None else
                                  f" (in the {scored[0]} of {scored[1]} scenes scored so far)")

    @property
    def filters(self) -> str:
        return self._describe(self.view, self.partial)

    def refresh(self) -> None:
        """Recompute the view with the same filters (the index scored more scenes), on the
        same sample; one that would show no sample is refused and the view stays."""
        self._show(self.view, self.sort)

    @property
    def current(self) -> Prediction:
        return self.predictions[self.order[self.pos]]

    def _show(self, view: Filters, sort: str) -> None:
        """Switch view, staying on the current sample when the new view holds it, else on its
        first; a view of no sample is refused (saying which filters) and the old one stays."""
        scored = self._scored(view, sort)     # before the order: the index moves meanwhile
        order = self._ordered(view, sort)
        if not order:
            raise BrowseError(f"no samples are {self._describe(view, scored)}: set another "
                              f"filter to {ANY!r} or 'all' first")
        here = self.order[self.pos]
        self.view, self.sort, self.order, self.partial = view, sort, order, scored
        self.pos = order.index(here) if here in order else 0

    def set_cell(self, cell: str) -> None:
        if cell in self.known and cell not in self.cells and not self.count(cell):
            raise BrowseError(f"no {cell} samples to show")
        if cell not in self.cells:
            raise BrowseError(f"cell {cell!r} is not offered here (use {', '.join(self.cells)})")
        self._show(replace(self.view, cell=cell), self.sort)

    def set_sort(self, sort: str) -> None:
        if sort not in self.sorts:
            raise BrowseError(f"unknown order {sort!r}: use one of {', '.join(self.sorts)}")
        self._show(self.view, sort)

    def set_bin(self, bin: int | None) -> None:
        """Only the samples whose decision's confidence is in reliability bin `bin` (None:
        any), as `confidence_bins` assigns them."""
        if bin is not None and (isinstance(bin, bool) or not isinstance(bin, int)
                                or not 0 <= bin < ECE_BINS):
            raise BrowseError(f"a confidence bin is 0 to {ECE_BINS - 1} or None, not {bin!r}")
        self._show(replace(self.view, bin=bin), self.sort)

    def set_kind(self, kind: str) -> None:
        """Only the samples whose instruction is of `kind`, a group of `kind_groups` as the
        accuracy by kind counts it ("any": every sample)."""
        if kind != ANY and kind not in self.kinds:
            known = ", ".join(self.kinds) or "none: these records name no kinds"
            raise BrowseError(f"unknown instruction kind {kind!r} (kinds here: {known})")
        self._show(replace(self.view, kind=kind), self.sort)

    def set_top1(self, top1: str) -> None:
        """Only the samples whose scene's best box is ("right") or is not ("wrong") the
        target."""
        if top1 not in TOP1:
            raise BrowseError(f"top-1 is one of {', '.join(TOP1)}, not {top1!r}")
        self._show(replace(self.view, top1=top1), self.sort)

    def set_category(self, category: str) -> None:
        """Only the failures whose first suggested category is `category`."""
        if category not in SUGGESTED:
            raise BrowseError(f"a suggested category is one of {', '.join(SUGGESTED)}, not "
                              f"{category!r}")
        self._show(replace(self.view, category=category), self.sort)

    def set_label(self, label: str) -> None:
        """Only the samples labelled `label` in the store (or not labelled at all); the store
        is read now, and `labelled` keeps it current for this tab's own saves."""
        if self.label_of is None:
            raise BrowseError("the label filter needs a label store (the labelling page)")
        if label not in LABELS:
            raise BrowseError(f"a label is one of {', '.join(LABELS)}, not {label!r}")
        if label != ANY:
            self.labels = {r.id: self.label_of(r) for r in self.predictions}
        self._show(replace(self.view, label=label), self.sort)

    def labelled(self, sample_id: str, category: str) -> None:
        """A label saved on the page: the next view change filters by it."""
        if self.label_of is not None:
            self.labels[sample_id] = category

    def set_p_range(self, lo: float, hi: float) -> None:
        """Only the samples whose p (the file's) is in [lo, hi]."""
        if not 0.0 <= lo <= hi <= 1.0:
            raise BrowseError(f"a p range is 0 <= low <= high <= 1, not {lo} to {hi}")
        self._show(replace(self.view, p_range=(float(lo), float(hi))), self.sort)

    def step(self, delta: int) -> bool:
        """Move by delta within the view, stopping at its ends; False when it could not move."""
        pos = min(max(self.pos + delta, 0), len(self.order) - 1)
        moved, self.pos = pos != self.pos, pos
        return moved

    def jump(self, pos: int) -> None:
        """Go to the view's pos-th sample (a grid tile's)."""
        if not 0 <= pos < len(self.order):
            raise BrowseError(f"this view has samples 0 to {len(self.order) - 1}, not {pos}")
        self.pos = pos

    def go_to(self, sample_id: str) -> None:
        sample_id = sample_id.strip()
        found = [i for i, r in enumerate(self.predictions) if r.id == sample_id]
        if not found:
            raise BrowseError(f"no sample {sample_id!r} in these predictions")
        if found[0] not in self.order:
            i = found[0]
            record = self.predictions[i]
            what = (repr(self.pair_cells[record.id]) if self.cell in PAIR_CELLS
                    else f"a {record.outcome}")
            if self.view == Filters(self.cell):
                raise BrowseError(f"sample {sample_id} is {what}, which the filter "
                                  f"{self.cell!r} hides")
            kinds = ", ".join(self.kinds_of[i]) or "no kind"
            raise BrowseError(f"sample {sample_id} is {what} of confidence "
                              f"{bin_range(int(self.bin_of[i]))} and {kinds}, which the filters "
                              f"{self.filters!r} hide")
        self.pos = self.order.index(found[0])


def compare_browser(comparison: Comparison, index: SceneIndex | None = None) -> Browser:
    """Compare mode's view: model A's records, filtered by comparison cell (and, with model A's
    SceneIndex, by A's top-1 and suggestion)."""
    return Browser([pair.a for pair in comparison.pairs], COMPARE_CELLS, comparison.cells(),
                   index=index)
