"""The comparison `tdu compare` and the viewer's compare mode share: pairs by sample id, the
four cells, counts per instruction kind and McNemar's exact p, against a hand-counted case."""

import pytest

from core_model.scoring.compare import (
    A_ONLY,
    B_ONLY,
    BOTH_RIGHT,
    BOTH_WRONG,
    Comparison,
    mcnemar_p,
    paired_comparison,
)

from .test_predictions import prediction

REL, ATTR = ["relation"], ["attribute"]
# (A's outcome, B's outcome, kinds): 5 A right B wrong, 1 A wrong B right, 2 both wrong,
# 2 both right
CASE = [("TP", "FN", REL), ("TN", "FP", REL), ("TN", "FP", ATTR), ("TP", "FN", REL),
        ("TP", "FN", ATTR), ("FN", "TP", REL), ("FP", "FP", ATTR), ("FN", "FN", REL),
        ("TP", "TP", ATTR), ("TN", "TN", REL)]


def models(case=CASE, ids=None):
    ids = ids or [f"s{i}" for i in range(len(case))]
    a = [prediction(oa, id=i, info={"kinds": k}) for i, (oa, _, k) in zip(ids, case, strict=True)]
    b = [prediction(ob, id=i, info={"kinds": k}) for i, (_, ob, k) in zip(ids, case, strict=True)]
    return a, b


def test_mcnemar_exact_p_by_hand():
    # 5 vs 1 discordant: 2 * (C(6,0) + C(6,1)) / 2^6 = 2 * 7 / 64
    assert mcnemar_p(5, 1) == pytest.approx(14 / 64)
    assert mcnemar_p(1, 5) == pytest.approx(14 / 64)
    assert mcnemar_p(3, 1) == pytest.approx(2 * (1 + 4) / 16)
    assert mcnemar_p(2, 2) == 1.0 and mcnemar_p(0, 0) == 1.0
    assert mcnemar_p(10, 0) == pytest.approx(2 / 2 ** 10)


def test_pairs_are_classified_and_counted_overall_and_per_kind():
    a, b = models()
    comparison = Comparison.of(a, list(reversed(b)))   # B's order does not matter
    assert [p.id for p in comparison.pairs] == [r.id for r in a]
    assert all(p.a.id == p.b.id for p in comparison.pairs)
    assert [p.cell for p in comparison.pairs] == [A_ONLY] * 5 + [B_ONLY] + [BOTH_WRONG] * 2 + \
        [BOTH_RIGHT] * 2
    overall = comparison.overall
    assert overall.counts == {A_ONLY: 5, B_ONLY: 1, BOTH_WRONG: 2, BOTH_RIGHT: 2}
    assert overall.n == 10 and overall.p == pytest.approx(14 / 64)
    kinds = comparison.by_kind()
    assert set(kinds) == {"all", "relation", "attribute only"}
    assert kinds["all"] == overall
    assert kinds["relation"].counts == {A_ONLY: 3, B_ONLY: 1, BOTH_WRONG: 1, BOTH_RIGHT: 1}
    assert kinds["relation"].p == pytest.approx(10 / 16)
    assert kinds["attribute only"].counts == {A_ONLY: 2, B_ONLY: 0, BOTH_WRONG: 1,
                                              BOTH_RIGHT: 1}
    assert kinds["attribute only"].p == pytest.approx(2 / 4)
    assert paired_comparison(a, b)["all"] == {"n": 10, "accuracy_a": 0.7, "accuracy_b": 0.3,
                                              "only_a": 5, "only_b": 1, "p": 14 / 64}


def test_different_samples_are_refused_naming_a_few_ids():
    a, _ = models()
    _, b = models(ids=[f"s{i}" for i in range(6)] + ["x1", "x2", "x3", "x4"])
    with pytest.raises(ValueError, match=r"4 only in the first, 4 only in the second \(only in "
                       r"the first: s6, s7, s8, \.\.\.; only in the second: x1, x2, x3, \.\.\.\)"):
        Comparison.of(a, b)
    with pytest.raises(ValueError, match=r"1 only in the second \(only in the second: x1\)"):
        Comparison.of(a[:2], b[:2] + [b[6]])
    with pytest.raises(ValueError, match="lists some sample twice"):
        Comparison.of(a + a[:1], a)
    relabelled = [prediction("TN", id="s0", info={})]
    with pytest.raises(ValueError, match="not the same data"):
        Comparison.of(a[:1], relabelled)
