"""The predictions file: a Prediction per line, byte for byte what `tdu eval` has always written,
its outcome and failures defined once, a bad line named by file and line."""

import json

import numpy as np
import pytest

from core_model.data.samples import Sample
from core_model.scoring.predictions import (
    OUTCOMES,
    P_TOLERANCE,
    TOP1_IOU,
    Prediction,
    PredictionsError,
    predictions_of,
    read_predictions,
    top1,
    write_predictions,
)

# lines as `tdu eval` wrote them before Prediction existed (the toy data's and a `tdu synth` one)
OLD_FILE = (
    '{"id": "16-o1-i0-r1", "split": "test", "image_file": "16.png", "instruction": "grab the '
    'green block", "cand_idx": 1, "cand_box": [94.87, 18.45, 127.19, 56.82], "target_box": '
    '[95.0, 16.0, 128.0, 52.0], "iou": 0.8013, "label": 1, "p": 0.4938136637210846, "pred": 0, '
    '"outcome": "FN", "object_index": 1, "instruction_index": 0, "info": {}, "checkpoint": '
    '"/tmp/ckpt"}\n'
    '{"id": "3-o0-i2-r7", "split": "test", "image_file": "3.png", "instruction": "the mug left '
    'of the box", "cand_idx": 7, "cand_box": [10.5, 20.0, 60.25, 80.0], "target_box": [200.0, '
    '20.0, 250.0, 80.0], "iou": 0.0, "label": 0, "p": 0.8125, "pred": 1, "outcome": "FP", '
    '"object_index": 0, "instruction_index": 2, "info": {"kinds": ["relation"], "planted": '
    '"AE"}, "checkpoint": "runs/a/best"}\n')
LABEL_PRED = {o: label_pred for label_pred, o in OUTCOMES.items()}


def prediction(outcome: str = "TP", **fields) -> Prediction:
    """A valid record of the given outcome; any field can be set."""
    label, pred = LABEL_PRED[outcome]
    base = dict(id="s0", split="test", image_file="0.png", instruction="grab the cup",
                cand_idx=0, cand_box=(10.0, 10.0, 50.0, 50.0),
                target_box=(10.0, 10.0, 50.0, 50.0), iou=1.0, label=label, p=0.9, pred=pred,
                object_index=0, instruction_index=0, info={}, checkpoint="ckpt")
    return Prediction(**{**base, **fields})


def test_an_old_file_reads_and_writes_back_byte_for_byte(tmp_path):
    old = tmp_path / "old.jsonl"
    old.write_text(OLD_FILE)
    first, second = read_predictions(old)
    assert (first.id, first.cand_idx, first.cand_box, first.p, first.outcome) == \
        ("16-o1-i0-r1", 1, (94.87, 18.45, 127.19, 56.82), 0.4938136637210846, "FN")
    assert second.info == {"kinds": ["relation"], "planted": "AE"} and second.is_failure
    new = tmp_path / "new.jsonl"
    write_predictions(new, [first, second])
    assert new.read_bytes() == old.read_bytes()


def test_what_eval_computes_is_written_as_before(tmp_path):
    sample = Sample(id="16-o1-i0-r1", image_file="16.png", object_index=1, instruction_index=0,
                    instruction="grab the green block", cand_idx=1,
                    cand_box=[94.87, 18.45, 127.19, 56.82], gt_box=[95.0, 16.0, 128.0, 52.0],
                    iou=0.8013, label=1)
    records = predictions_of([sample], np.array([0.4938136637210846], np.float32), "test",
                             "/tmp/ckpt")
    path = tmp_path / "p.jsonl"
    write_predictions(path, records)
    assert path.read_text() == OLD_FILE.splitlines(keepends=True)[0]
    assert read_predictions(path) == records


def test_a_record_round_trips(tmp_path):
    records = [prediction(o, id=f"s{k}", p=0.1 + k / 10, info={"kinds": ["location"]})
               for k, o in enumerate(("TP", "TN", "FP", "FN"))]
    assert [Prediction.from_json(json.loads(json.dumps(r.to_json()))) for r in records] == records
    write_predictions(tmp_path / "p.jsonl", records)
    assert read_predictions(tmp_path / "p.jsonl") == records
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("outcome, failure", [("TP", False), ("TN", False), ("FP", True),
                                              ("FN", True)])
def test_fp_and_fn_are_the_failures(outcome, failure):
    r = prediction(outcome)
    assert r.outcome == outcome and r.to_json()["outcome"] == outcome
    assert r.is_failure is failure


def test_a_recomputed_p_agrees_within_the_tolerance():
    r = prediction(p=0.5)
    assert r.agrees(0.5 + P_TOLERANCE / 2) and r.agrees(0.5 - P_TOLERANCE / 2)
    assert not r.agrees(0.5 + 2 * P_TOLERANCE)


@pytest.mark.parametrize("line, message", [
    ("{not json", "line 3: not JSON"),
    ("[1, 2]", "line 3: a line must be a JSON object; got list"),
    (json.dumps({"id": "s9", "p": 0.3}), "line 3: lacks split, image_file"),
    (json.dumps({**prediction().to_json(), "p": "high"}), "line 3: bad p 'high'"),
    (json.dumps({**prediction().to_json(), "cand_box": [1.0, 2.0]}), "line 3: bad cand_box"),
    (json.dumps({**prediction().to_json(), "label": 2}), "line 3: label 2 and pred 1 must be"),
    (json.dumps({**prediction("TP").to_json(), "outcome": "FN"}),
     "line 3: outcome FN, but label 1 and pred 1 make a TP"),
])
def test_a_bad_line_is_named_by_file_and_line(tmp_path, line, message):
    path = tmp_path / "p.jsonl"
    path.write_text(json.dumps(prediction().to_json()) + "\n\n" + line + "\n")
    with pytest.raises(PredictionsError, match=f"p.jsonl {message}"):
        read_predictions(path)


# --- the scene's top-1 outcome ------------------------------------------------------------

TARGET = (100.0, 100.0, 200.0, 200.0)
SCENE = np.array([[100, 100, 200, 200],      # r0: the target's own box
                  [110, 100, 210, 200],      # r1: shifted, IoU 0.82, still the target
                  [300, 300, 400, 400],      # r2: another object
                  [100, 100, 200, 120]])     # r3: overlaps the target, IoU 0.2


def test_top1_is_right_when_the_best_box_overlaps_the_target_enough():
    t = top1([0.1, 0.9, 0.3, 0.2], SCENE, TARGET)
    assert t.best == (1,) and t.correct and t.iou[0] == pytest.approx(9000 / 11000)
    assert t.p == pytest.approx(0.9)


def test_top1_is_wrong_when_another_object_or_a_poor_overlap_wins():
    assert not top1([0.8, 0.1, 0.95, 0.2], SCENE, TARGET).correct
    poor = top1([0.3, 0.1, 0.2, 0.7], SCENE, TARGET)
    assert poor.best == (3,) and poor.iou[0] == pytest.approx(0.2) and not poor.correct
    edge = np.array([[100, 100, 200, 150]])                   # IoU exactly TOP1_IOU: right
    assert top1([0.5], edge, TARGET).iou[0] == TOP1_IOU and top1([0.5], edge, TARGET).correct


def test_a_tie_for_the_top_is_right_only_when_every_tied_box_is_the_target():
    both = top1([0.9, 0.9, 0.3, 0.2], SCENE, TARGET)
    assert both.best == (0, 1) and both.correct
    for probs in ([0.9, 0.1, 0.9, 0.2], [0.1, 0.1, 0.9, 0.9], [1.0, 1.0, 1.0, 1.0]):
        t = top1(probs, SCENE, TARGET)
        assert len(t.best) >= 2 and not t.correct, probs


def test_top1_refuses_what_is_not_a_scene():
    with pytest.raises(ValueError, match="one \\[4\\] box per p"):
        top1([0.1, 0.2], SCENE, TARGET)
    with pytest.raises(ValueError, match="4 numbers"):
        top1([0.1] * 4, SCENE, (1.0, 2.0))
    with pytest.raises(ValueError, match="without regions"):
        top1([], np.zeros((0, 4)), TARGET)
    with pytest.raises(ValueError, match="finite"):
        top1([0.1, float("nan"), 0.2, 0.3], SCENE, TARGET)
