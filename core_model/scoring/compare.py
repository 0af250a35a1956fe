"""Two checkpoints' predictions on the same samples, paired: which samples each gets right,
overall and per instruction kind, and McNemar's exact p. `tdu compare` prints it and the
viewer's compare mode browses it, so both count the same samples the same way.

Pairing cancels the variance of the test set, so it resolves differences that separate test
runs cannot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .evaluate import kind_groups
from .predictions import Prediction

A_ONLY, B_ONLY, BOTH_WRONG, BOTH_RIGHT = ("A right B wrong", "A wrong B right", "both wrong",
                                          "both right")
PAIR_CELLS = (A_ONLY, B_ONLY, BOTH_WRONG, BOTH_RIGHT)
NAMED = 3   # ids a mismatch error names


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar test: the chance of a split of the discordant samples at least
    this uneven if both models were equally accurate (a binomial with p = 1/2)."""
    n, k = only_a + only_b, min(only_a, only_b)
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)


@dataclass(frozen=True)
class Pair:
    """One sample as both models scored it."""

    a: Prediction
    b: Prediction

    @property
    def id(self) -> str:
        return self.a.id

    @property
    def cell(self) -> str:
        right_a, right_b = self.a.pred == self.a.label, self.b.pred == self.b.label
        return (BOTH_RIGHT if right_a and right_b else A_ONLY if right_a
                else B_ONLY if right_b else BOTH_WRONG)


@dataclass(frozen=True)
class CellCounts:
    """How many pairs of a group fall in each cell, and what that says of A against B."""

    counts: dict[str, int]

    @property
    def n(self) -> int:
        return sum(self.counts.values())

    @property
    def p(self) -> float:
        return mcnemar_p(self.counts[A_ONLY], self.counts[B_ONLY])

    def as_json(self) -> dict:
        """The group as `tdu compare --json` has always printed it."""
        c, n = self.counts, self.n
        return {"n": n, "accuracy_a": (c[A_ONLY] + c[BOTH_RIGHT]) / n,
                "accuracy_b": (c[B_ONLY] + c[BOTH_RIGHT]) / n, "only_a": c[A_ONLY],
                "only_b": c[B_ONLY], "p": self.p}


def _ids_named(ids: set[str]) -> str:
    named = ", ".join(sorted(ids)[:NAMED])
    return named + (", ..." if len(ids) > NAMED else "")


@dataclass(frozen=True)
class Comparison:
    """Model A's and model B's predictions paired by sample id, in A's order."""

    pairs: tuple[Pair, ...]

    @classmethod
    def of(cls, a: list[Prediction], b: list[Prediction]) -> Comparison:
        """Pair two prediction lists; ValueError when they are not of the same samples (a few
        of the ids only one has are named) or a sample's label differs."""
        by_id = {r.id: r for r in b}
        ids_a = [r.id for r in a]
        if len(by_id) != len(b) or len(set(ids_a)) != len(a):
            raise ValueError("a predictions file lists some sample twice")
        missing, extra = set(ids_a) - by_id.keys(), by_id.keys() - set(ids_a)
        if missing or extra:
            named = "; ".join(f"only in the {which}: {_ids_named(ids)}"
                              for which, ids in (("first", missing), ("second", extra)) if ids)
            raise ValueError(f"the two files do not score the same samples: {len(missing)} "
                             f"only in the first, {len(extra)} only in the second ({named}); "
                             f"evaluate both on the same --data, --split, --size and "
                             f"--data-seed")
        pairs = []
        for ra in a:
            rb = by_id[ra.id]
            if ra.label != rb.label:
                raise ValueError(f"sample {ra.id} has label {ra.label} in the first file and "
                                 f"{rb.label} in the second: not the same data")
            pairs.append(Pair(ra, rb))
        return cls(tuple(pairs))

    def cells(self) -> dict[str, str]:
        """Each sample id's cell."""
        return {pair.id: pair.cell for pair in self.pairs}

    def by_kind(self) -> dict[str, CellCounts]:
        """Cell counts overall ("all") and per instruction kind, as `accuracy_by_kind` groups
        the samples."""
        groups: dict[str, dict[str, int]] = {}
        for pair in self.pairs:
            for g in kind_groups(pair.a.info):
                counts = groups.setdefault(g, dict.fromkeys(PAIR_CELLS, 0))
                counts[pair.cell] += 1
        return {g: CellCounts(c) for g, c in groups.items()}

    @property
    def overall(self) -> CellCounts:
        return CellCounts({cell: sum(p.cell == cell for p in self.pairs) for cell in PAIR_CELLS})


def sorted_groups(groups: dict) -> list:
    """"all" first, then the kinds by name: how every comparison table lists them."""
    return sorted(groups.items(), key=lambda kv: (kv[0] != "all", kv[0]))


def paired_comparison(a: list[Prediction], b: list[Prediction]) -> dict:
    """Two models' predictions on the same samples: accuracy of each, the samples only one of
    them gets right, overall and per instruction kind, and McNemar's p."""
    return {g: counts.as_json() for g, counts in Comparison.of(a, b).by_kind().items()}


def format_comparison(groups: dict[str, dict]) -> str:
    lines = [f"  {'instructions':18s} {'n':>6s} {'A':>7s} {'B':>7s} {'only A':>7s} "
             f"{'only B':>7s}  McNemar p"]
    for g, m in sorted_groups(groups):
        lines.append(f"  {g:18s} {m['n']:6d} {100 * m['accuracy_a']:6.2f}% "
                     f"{100 * m['accuracy_b']:6.2f}% {m['only_a']:7d} {m['only_b']:7d}  "
                     f"{m['p']:.3g}")
    return "\n".join(lines)
