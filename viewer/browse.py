"""Which predictions a tab steps through: a confusion cell (or, comparing two checkpoints, a
comparison cell), an order by confidence, a position.

Pure list logic over `tdu eval` records, so the dataset page's navigation is tested without a
browser. Each tab owns one Browser; the records themselves are shared and never changed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from core_model.scoring.compare import PAIR_CELLS, Comparison
from core_model.scoring.predictions import FAILURES, Prediction

CELLS = ("all", "TP", "TN", "FP", "FN", "failures")   # failures: FP and FN (section V-E)
FAILURE_CELLS = ("failures", *FAILURES)
COMPARE_CELLS = ("all", *PAIR_CELLS)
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
        self.cell, self.sort = self.cells[0], "file order"
        self.order = self._ordered(self.cell, self.sort)
        self.pos = 0

    def count(self, cell: str) -> int:
        return sum(in_cell(r, cell, self.pair_cells) for r in self.predictions)

    def _ordered(self, cell: str, sort: str) -> list[int]:
        if sort not in SORTS:
            raise BrowseError(f"unknown order {sort!r}: use one of {', '.join(SORTS)}")
        chosen = [i for i, r in enumerate(self.predictions) if in_cell(r, cell, self.pair_cells)]
        key = SORTS[sort]
        return chosen if key is None else sorted(chosen, key=lambda i: key(self.predictions[i]))

    @property
    def current(self) -> Prediction:
        return self.predictions[self.order[self.pos]]

    def _show(self, cell: str, sort: str) -> None:
        """Switch view, staying on the current sample when the new view holds it."""
        here = self.order[self.pos]
        self.cell, self.sort = cell, sort
        self.order = self._ordered(cell, sort)
        self.pos = self.order.index(here) if here in self.order else 0

    def set_cell(self, cell: str) -> None:
        if cell in self.known and cell not in self.cells and not self.count(cell):
            raise BrowseError(f"no {cell} samples to show")
        if cell not in self.cells:
            raise BrowseError(f"cell {cell!r} is not offered here (use {', '.join(self.cells)})")
        self._show(cell, self.sort)

    def set_sort(self, sort: str) -> None:
        if sort not in SORTS:
            raise BrowseError(f"unknown order {sort!r}: use one of {', '.join(SORTS)}")
        self._show(self.cell, sort)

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
            record = self.predictions[found[0]]
            what = (repr(self.pair_cells[record.id]) if self.cell in PAIR_CELLS
                    else f"a {record.outcome}")
            raise BrowseError(f"sample {sample_id} is {what}, which the filter "
                              f"{self.cell!r} hides")
        self.pos = self.order.index(found[0])


def compare_browser(comparison: Comparison) -> Browser:
    """Compare mode's view: model A's records, filtered by comparison cell."""
    return Browser([pair.a for pair in comparison.pairs], COMPARE_CELLS, comparison.cells())
