"""Which predictions a tab steps through: a confusion cell (or, comparing two checkpoints, a
comparison cell) AND a confidence bin AND an instruction kind ("any" for each), an order by
confidence, a position.

Pure list logic over `tdu eval` records, so the dataset page's navigation is tested without a
browser. Each tab owns one Browser; the records themselves are shared and never changed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

from core_model.scoring.calibration import ECE_BINS, Reliability, confidence_bins
from core_model.scoring.compare import PAIR_CELLS, Comparison
from core_model.scoring.evaluate import kind_groups
from core_model.scoring.predictions import FAILURES, Prediction

CELLS = ("all", "TP", "TN", "FP", "FN", "failures")   # failures: FP and FN (section V-E)
FAILURE_CELLS = ("failures", *FAILURES)
COMPARE_CELLS = ("all", *PAIR_CELLS)
ANY = "any"     # no bin or kind filter
SORTS: dict[str, Callable[[Prediction], float] | None] = {
    "file order": None,
    "p ascending": lambda r: r.p,
    "p descending": lambda r: -r.p,
    "|p - 0.5| ascending (least sure first)": lambda r: abs(r.p - 0.5),
    "|p - 0.5| descending (surest first)": lambda r: -abs(r.p - 0.5),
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


class Browser:
    """A filtered, sorted view of the predictions and the position in it. With `pair_cells`
    (each sample id's comparison cell) it also offers the comparison cells."""

    def __init__(self, predictions: Sequence[Prediction], cells: Sequence[str] = CELLS,
                 pair_cells: Mapping[str, str] | None = None):
        known = CELLS + PAIR_CELLS if pair_cells is not None else CELLS
        unknown = set(cells) - set(known)
        if unknown:
            raise ValueError(f"unknown cells {sorted(unknown)}: use some of {', '.join(known)}")
        self.predictions, self.pair_cells, self.known = predictions, pair_cells, known
        self.cells = tuple(c for c in cells if self.count(c))
        if not self.cells:
            raise BrowseError(f"no predictions in {' or '.join(cells)}")
        self.bin_of = confidence_bins(np.array([r.p for r in predictions]))
        self.kinds_of = [[g for g in kind_groups(r.info) if g != "all"] for r in predictions]
        self.kinds = tuple(sorted({k for ks in self.kinds_of for k in ks}))
        self.cell, self.sort, self.bin, self.kind = self.cells[0], "file order", None, ANY
        self.order = self._ordered(self.cell, self.sort, self.bin, self.kind)
        self.pos = 0

    def count(self, cell: str) -> int:
        return sum(in_cell(r, cell, self.pair_cells) for r in self.predictions)

    def _ordered(self, cell: str, sort: str, bin: int | None, kind: str) -> list[int]:
        if sort not in SORTS:
            raise BrowseError(f"unknown order {sort!r}: use one of {', '.join(SORTS)}")
        chosen = [i for i, r in enumerate(self.predictions) if in_cell(r, cell, self.pair_cells)
                  and (bin is None or self.bin_of[i] == bin)
                  and (kind == ANY or kind in self.kinds_of[i])]
        key = SORTS[sort]
        return chosen if key is None else sorted(chosen, key=lambda i: key(self.predictions[i]))

    @staticmethod
    def describe(cell: str, bin: int | None, kind: str) -> str:
        """The filters in words, e.g. "FP, confidence 0.93-1.00, kind location"."""
        return ", ".join([cell] + ([] if bin is None else [f"confidence {bin_range(bin)}"])
                         + ([] if kind == ANY else [f"kind {kind}"]))

    @property
    def filters(self) -> str:
        return self.describe(self.cell, self.bin, self.kind)

    @property
    def current(self) -> Prediction:
        return self.predictions[self.order[self.pos]]

    def _show(self, cell: str, sort: str, bin: int | None, kind: str) -> None:
        """Switch view, staying on the current sample when the new view holds it, else on its
        first; a view of no sample is refused (saying which filters) and the old one stays."""
        order = self._ordered(cell, sort, bin, kind)
        if not order:
            raise BrowseError(f"no samples are {self.describe(cell, bin, kind)}: set another "
                              f"filter to {ANY!r} or 'all' first")
        here = self.order[self.pos]
        self.cell, self.sort, self.bin, self.kind, self.order = cell, sort, bin, kind, order
        self.pos = order.index(here) if here in order else 0

    def set_cell(self, cell: str) -> None:
        if cell in self.known and cell not in self.cells and not self.count(cell):
            raise BrowseError(f"no {cell} samples to show")
        if cell not in self.cells:
            raise BrowseError(f"cell {cell!r} is not offered here (use {', '.join(self.cells)})")
        self._show(cell, self.sort, self.bin, self.kind)

    def set_sort(self, sort: str) -> None:
        if sort not in SORTS:
            raise BrowseError(f"unknown order {sort!r}: use one of {', '.join(SORTS)}")
        self._show(self.cell, sort, self.bin, self.kind)

    def set_bin(self, bin: int | None) -> None:
        """Only the samples whose decision's confidence is in reliability bin `bin` (None:
        any), as `confidence_bins` assigns them."""
        if bin is not None and (isinstance(bin, bool) or not isinstance(bin, int)
                                or not 0 <= bin < ECE_BINS):
            raise BrowseError(f"a confidence bin is 0 to {ECE_BINS - 1} or None, not {bin!r}")
        self._show(self.cell, self.sort, bin, self.kind)

    def set_kind(self, kind: str) -> None:
        """Only the samples whose instruction is of `kind`, a group of `kind_groups` as the
        accuracy by kind counts it ("any": every sample)."""
        if kind != ANY and kind not in self.kinds:
            known = ", ".join(self.kinds) or "none: these records name no kinds"
            raise BrowseError(f"unknown instruction kind {kind!r} (kinds here: {known})")
        self._show(self.cell, self.sort, self.bin, kind)

    def step(self, delta: int) -> bool:
        """Move by delta within the view, stopping at its ends; False when it could not move."""
        pos = min(max(self.pos + delta, 0), len(self.order) - 1)
        moved, self.pos = pos != self.pos, pos
        return moved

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
            if self.bin is None and self.kind == ANY:
                raise BrowseError(f"sample {sample_id} is {what}, which the filter "
                                  f"{self.cell!r} hides")
            kinds = ", ".join(self.kinds_of[i]) or "no kind"
            raise BrowseError(f"sample {sample_id} is {what} of confidence "
                              f"{bin_range(int(self.bin_of[i]))} and {kinds}, which the filters "
                              f"{self.filters!r} hide")
        self.pos = self.order.index(found[0])


def compare_browser(comparison: Comparison) -> Browser:
    """Compare mode's view: model A's records, filtered by comparison cell."""
    return Browser([pair.a for pair in comparison.pairs], COMPARE_CELLS, comparison.cells())
