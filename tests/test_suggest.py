"""Suggested error categories: each rule fires on its evidence, the order holds, the function is
pure, and the agreement table counts right."""

import numpy as np
import pytest

from recordings.agreement import Agreement
from recordings.suggest import CATEGORIES, ORDER, suggest

from .test_predictions import prediction as record

# a tabletop: the target (0) and three other objects well apart
GT = np.array([[100, 100, 160, 150], [300, 100, 360, 150], [100, 300, 160, 350],
               [300, 300, 360, 350]], np.float32)


def prediction(cand=0, target=GT[0]):
    return record("TP" if cand == 0 else "FP", cand_idx=cand,
                  target_box=tuple(float(v) for v in target))


def categories(*args, **kwargs):
    return [s.category for s in suggest(*args, **kwargs)]


@pytest.fixture()
def plain(tokenizer):
    return tokenizer.tokenize("grab the red cup")


def test_nothing_special_is_an_other_comprehension_error(plain):
    out = suggest(prediction(), GT, [0.3, 0.9, 0.1, 0.05], plain, GT)
    assert [s.category for s in out] == ["OCE"] and out[0].reason


def test_a_word_split_into_pieces_or_unknown_is_oov(tokenizer):
    enc = tokenizer.tokenize("grab the white rectangle small box")
    out = suggest(prediction(), GT, [0.3, 0.9, 0.1, 0.05], enc, GT)
    assert out[0].category == "OOV" and '"rectangle"' in out[0].reason and "##" in out[0].reason
    unk = tokenizer.tokenize("grab the 🍾 please")
    assert categories(prediction(), GT, [0.3, 0.9, 0.1, 0.05], unk, GT) == ["OOV"]


def test_a_tiny_or_thin_target_is_insufficient_visual_information(plain):
    thin = np.array([100, 100, 106, 160], np.float32)        # a pen seen edge on
    gt = np.concatenate([[thin], GT[1:]])
    out = suggest(prediction(target=thin), np.concatenate([[thin], GT[1:]]),
                  [0.2, 0.9, 0.1, 0.1], plain, gt)
    assert out[0].category == "IVI" and "6 x 60" in out[0].reason and "thin" in out[0].reason
    tiny = np.array([100, 100, 114, 114], np.float32)
    out = suggest(prediction(target=tiny), np.concatenate([[tiny], GT[1:]]),
                  [0.2, 0.9, 0.1, 0.1], plain, np.concatenate([[tiny], GT[1:]]))
    assert out[0].category == "IVI" and "small" in out[0].reason


def test_a_region_spanning_several_objects_is_an_excessive_region(plain):
    # the target lies diagonally: its region also holds two neighbours
    target = np.array([100, 100, 260, 250], np.float32)
    gt = np.array([target, [150, 110, 200, 150], [200, 200, 250, 240], [400, 400, 450, 450]])
    out = suggest(prediction(target=target), gt, [0.2, 0.6, 0.1, 0.1], plain, gt)
    assert out[0].category == "ER" and "r0 spans 3 objects" in out[0].reason
    # a wrongly chosen candidate that covers the target and its neighbour
    regions = np.concatenate([GT, [[90, 90, 370, 160]]])
    out = suggest(prediction(cand=4), regions, [0.2, 0.1, 0.1, 0.1, 0.8], plain, GT)
    assert out[0].reason == "candidate r4 spans the target and 1 other object"
    # ... but a candidate spanning two other objects, without the target, is no sign of ER
    regions = np.concatenate([GT, [[290, 90, 370, 360]]])
    assert categories(prediction(cand=4), regions, [0.2, 0.1, 0.1, 0.1, 0.8], plain,
                      GT) == ["OCE"]


def test_neighbours_filling_the_region_are_an_excessive_region(plain):
    target = np.array([100, 100, 200, 200], np.float32)
    neighbour = np.array([150, 80, 260, 220], np.float32)     # fills half of it, not inside
    gt = np.array([target, neighbour, GT[3]])
    out = suggest(prediction(target=target), gt, [0.2, 0.7, 0.1], plain, gt)
    assert out[0].category == "ER" and "50%" in out[0].reason


def test_two_objects_close_in_p_or_a_location_that_does_not_settle_is_ambiguous(tokenizer,
                                                                                  plain):
    out = suggest(prediction(), GT, [0.52, 0.58, 0.1, 0.05], plain, GT)
    assert out[0].category == "AE" and "r1 and r0" in out[0].reason
    # far apart in p, but the location phrase leaves both accepted
    where = tokenizer.tokenize("grab the red cup in the upper left box")
    assert categories(prediction(), GT, [0.55, 0.95, 0.1, 0.05], where, GT) == ["AE"]
    assert categories(prediction(), GT, [0.55, 0.95, 0.1, 0.05], plain, GT) == ["OCE"]
    # a flat scene, where every object is as likely, is not two objects
    assert categories(prediction(), GT, [0.52, 0.58, 0.55, 0.5], plain, GT) == ["OCE"]
    assert categories(prediction(), GT, [0.55, 0.95, 0.6, 0.05], where, GT) == ["OCE"]
    # two boxes of one object are not two objects
    dup = np.concatenate([GT, [[101, 101, 161, 151]]])
    assert categories(prediction(), dup, [0.5, 0.1, 0.1, 0.05, 0.52], plain, GT) == ["OCE"]


def test_every_matching_category_is_listed_most_specific_first(tokenizer):
    thin = np.array([100, 100, 106, 160], np.float32)
    gt = np.concatenate([[thin], GT[1:]])
    enc = tokenizer.tokenize("grab the rectangle in the upper left box")
    out = categories(prediction(target=thin), gt, [0.55, 0.6, 0.1, 0.05], enc, gt)
    assert out == ["IVI", "OOV", "AE"] == [c for c in ORDER if c in out]
    assert set(ORDER) | {"OCE"} == set(CATEGORIES)


def test_suggest_is_pure_and_refuses_inconsistent_input(plain):
    boxes, probs, gt = GT.copy(), np.array([0.3, 0.9, 0.1, 0.05]), GT.copy()
    pred = prediction()
    first = suggest(pred, boxes, probs, plain, gt)
    assert suggest(pred, boxes, probs, plain, gt) == first
    assert np.array_equal(boxes, GT) and np.array_equal(gt, GT) and pred == prediction()
    with pytest.raises(ValueError, match="4 boxes but 3 probabilities"):
        suggest(pred, boxes, probs[:3], plain, gt)
    with pytest.raises(ValueError, match="cand_idx 7"):
        suggest(prediction(cand=7), boxes, probs, plain, gt)


def test_agreement_counts_rows_by_reference_and_leaves_unknown_causes_out():
    a = Agreement()
    for ref, sug in [("ER", "ER"), ("ER", "OCE"), ("OOV", "OOV"), (None, "AE"), ("IVI", "ER")]:
        a.add(ref, sug)
    assert (a.agreed, a.total) == (2, 4) and a.rate == 0.5
    assert a.table["none"]["AE"] == 1 and a.table["ER"] == {"ER": 1, "AE": 0, "OOV": 0,
                                                           "IVI": 0, "OCE": 1}
    text = a.format()
    assert "2 of 4 failures (50.0 %)" in text and "none" in text.splitlines()[-1]


def test_a_suggestion_names_the_regions_its_reason_speaks_of(tokenizer, plain):
    ambiguous = suggest(prediction(), GT, [0.52, 0.58, 0.1, 0.05], plain, GT)[0]
    assert ambiguous.regions == (1, 0)
    thin = np.array([100, 100, 106, 160], np.float32)
    ivi = suggest(prediction(target=thin), np.concatenate([[thin], GT[1:]]),
                  [0.2, 0.9, 0.1, 0.1], plain, np.concatenate([[thin], GT[1:]]))[0]
    assert ivi.category == "IVI" and ivi.regions == ()    # the target is no region
    regions = np.concatenate([GT, [[90, 90, 370, 160]]])
    er = suggest(prediction(cand=4), regions, [0.2, 0.1, 0.1, 0.1, 0.8], plain, GT)[0]
    assert er.regions == (4,)
    enc = tokenizer.tokenize("grab the white rectangle small box")
    assert suggest(prediction(), GT, [0.3, 0.9, 0.1, 0.05], enc, GT)[0].regions == ()
    assert suggest(prediction(), GT, [0.3, 0.9, 0.1, 0.05], plain, GT)[0].regions == ()


def occlusion(kind, units, base, cand, deltas):
    """An Occlusion of candidate `cand` whose p moves by `deltas` (one per unit)."""
    from core_model.scoring.probes import Occlusion
    base = np.asarray(base, np.float64)
    probs = np.full((len(units), len(base)), np.nan)
    probs[:, cand] = base[cand] + np.asarray(deltas, np.float64)
    return Occlusion(kind, list(units), base, probs, cand, int(np.argmax(base)))


def word_evidence(encoding, probs, cand, moves):
    from recordings.suggest import Evidence
    units = [w.text for w in encoding.words]
    return Evidence(words=occlusion("word (mask)", units, probs, cand,
                                    [moves.get(u, 0.0) for u in units]))


def region_evidence(probs, cand, moves):
    from recordings.suggest import Evidence
    deltas = [np.nan if r == cand else moves.get(r, 0.0) for r in range(len(probs))]
    return Evidence(regions=occlusion("region", [f"region {r}" for r in range(len(probs))],
                                      probs, cand, deltas))


def test_a_location_word_that_alone_flips_a_false_positive_is_cited_as_ambiguous(tokenizer):
    where = tokenizer.tokenize("grab the red cup on the left")
    probs = [0.3, 0.9, 0.1, 0.05]
    assert categories(prediction(cand=1), GT, probs, where, GT) == ["OCE"]
    decides = word_evidence(where, probs, 1, {"left": -0.62, "red": 0.03, "cup": -0.01})
    out = suggest(prediction(cand=1), GT, probs, where, GT, evidence=decides)
    assert [s.category for s in out] == ["AE"] and out[0].regions == (1,)
    assert out[0].reason.startswith("occlusion: ")
    assert 'masking "left" moves p by -0.62 while masking "red" moves it by +0.03' in out[0].reason
    # the colour word moves p too: the location phrase did not decide alone
    both = word_evidence(where, probs, 1, {"left": -0.62, "red": -0.3})
    assert categories(prediction(cand=1), GT, probs, where, GT, evidence=both) == ["OCE"]
    # masking it moves p but does not flip the decision
    weak = word_evidence(where, probs, 1, {"left": -0.3})
    assert categories(prediction(cand=1), GT, probs, where, GT, evidence=weak) == ["OCE"]


def test_a_region_whose_removal_flips_the_decision_is_named_as_the_confusing_one(plain):
    probs = [0.3, 0.9, 0.1, 0.05]
    flip = region_evidence(probs, 1, {2: -0.6, 3: -0.1})
    out = suggest(prediction(cand=1), GT, probs, plain, GT, evidence=flip)
    assert [s.category for s in out] == ["AE"] and out[0].regions == (2,)
    assert out[0].reason == ("occlusion: removing r2 flips the decision (p 0.90 -> 0.30): r2 "
                             "is the confusing region")
    # ER already fired: occlusion supports it and its region joins the ones named
    regions = np.concatenate([GT, [[90, 90, 370, 160]]])
    er_probs = [0.2, 0.1, 0.1, 0.1, 0.8]
    out = suggest(prediction(cand=4), regions, er_probs, plain, GT,
                  evidence=region_evidence(er_probs, 4, {1: -0.45}))
    assert [s.category for s in out] == ["ER"] and out[0].regions == (4, 1)
    assert out[0].reason == ("candidate r4 spans the target and 1 other object; occlusion "
                             "supports it: removing r1 flips the decision (p 0.80 -> 0.35)")


def test_occlusion_supports_an_ambiguity_that_fired_and_changes_nothing_without_a_flip(
        tokenizer, plain):
    probs = [0.52, 0.58, 0.1, 0.05]
    first = suggest(prediction(), GT, probs, plain, GT)[0]
    out = suggest(prediction(), GT, probs, plain, GT, evidence=region_evidence(probs, 0, {1: -0.4}))
    assert out[0].category == "AE" and out[0].regions == (1, 0)
    assert out[0].reason == (f"{first.reason}; occlusion supports it: removing r1 flips the "
                             f"decision (p 0.52 -> 0.12)")
    # no edit flips the decision: every rule's output is the one without evidence
    where = tokenizer.tokenize("grab the red cup in the upper left box")
    for enc, p in ((plain, [0.3, 0.9, 0.1, 0.05]), (where, [0.55, 0.95, 0.1, 0.05])):
        calm = word_evidence(enc, p, 0, {w.text: 0.01 for w in enc.words})
        assert suggest(prediction(), GT, p, enc, GT, evidence=calm) == suggest(
            prediction(), GT, p, enc, GT)


def test_evidence_of_another_candidate_is_refused(plain):
    probs = [0.3, 0.9, 0.1, 0.05]
    with pytest.raises(ValueError, match="occlusion is of candidate 1 .* not of candidate 0"):
        suggest(prediction(), GT, probs, plain, GT, evidence=region_evidence(probs, 1, {}))
