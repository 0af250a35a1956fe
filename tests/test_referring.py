"""The top-1 (referring) metric: one answer per (image, instruction), on the detector's regions
and on the annotated boxes, its breakdown, its file and `tdu eval` / `tdu compare` around it."""

import json
import subprocess
import sys
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from core_model import make_config
from core_model.cli import main
from core_model.data.boxes import iou_matrix
from core_model.data.dataset import MLUFIDataset
from core_model.model.paths import BUNDLED_DEMO
from core_model.scoring.calibration import probabilities
from core_model.scoring.referring import (
    ReferringScene,
    SetOutcome,
    box_outcome,
    detector_outcome,
    paired_top1,
    read_scenes,
    referring_groups,
    score_scenes,
    summarize,
    write_scenes,
)
from core_model.scoring.scorer import Scorer

from .toydata import make_toy_dataset

RELATION = {"kinds": ["attribute", "relation"], "needs_context": True,
            "relation": {"type": "left_of", "anchors": [1]}}
LEFT, BLUE, RIGHT = ([20, 50, 60, 90], [90, 50, 130, 90], [160, 50, 200, 90])   # xyxy


def lookalikes(root):
    """One image: a red block left of a blue one and its look-alike right of it; each red one
    named only by its relation to the blue one."""
    (root / "image_file").mkdir(parents=True)
    image = np.full((150, 220, 3), 128, np.uint8)
    objects = []
    for box, colour, text, info in (
            (LEFT, (220, 40, 40), "the red block left of the blue block", RELATION),
            (BLUE, (40, 70, 220), "the blue block", {"kinds": ["attribute"]}),
            (RIGHT, (220, 40, 40), "the red block right of the blue block",
             {**RELATION, "relation": {"type": "right_of", "anchors": [1]}})):
        cv2.rectangle(image, tuple(box[:2]), tuple(box[2:]), colour, -1)
        objects.append({"bbox": {"x": box[0], "y": box[1], "width": box[2] - box[0],
                                 "height": box[3] - box[1]}, "dest_box": "tl",
                        "instructions": [text], "instruction_info": [info]})
    cv2.imwrite(str(root / "image_file" / "0.png"), image)
    (root / "en.test.jsonl").write_text(json.dumps({"image_file": "0.png",
                                                    "objects": objects}) + "\n")
    return root


class PickingScorer:
    """A model stub: p = 0.9 IoU with the box `pick(instruction)` names, + 0.05, so its best
    region is the one on that box."""

    def __init__(self, pick):
        self.pick = pick

    def prepare(self, scene):
        return scene

    def score(self, scene, instruction):
        ious = iou_matrix(scene.boxes, np.array([self.pick(instruction)], np.float32))[:, 0]
        probs = 0.9 * ious + 0.05
        margin = np.log(probs / (1 - probs))
        return SimpleNamespace(probs=probs, logits=np.stack([0 * margin, margin], axis=1))


def scenes_of(scorer, root, tokenizer):
    """seed 1: the simulated detector finds all three blocks (its misses drop a sample)."""
    dataset = MLUFIDataset(root, "test", make_config("tiny", region_features="cnn"), tokenizer,
                           size=None, seed=1, progress=False)
    return {s.instruction: s for s in score_scenes(scorer, dataset, split="test",
                                                   checkpoint="stub", progress=False)}


def test_the_relation_decides_between_look_alikes(tmp_path, tokenizer):
    root = lookalikes(tmp_path / "data")

    def reads_relation(text):
        return RIGHT if "right of" in text else BLUE if text == "the blue block" else LEFT

    right = scenes_of(PickingScorer(reads_relation), root, tokenizer)
    assert len(right) == 3
    assert all(s.detector.right and s.boxes.right for s in right.values())
    ignores = scenes_of(PickingScorer(lambda text: BLUE if text == "the blue block" else LEFT),
                        root, tokenizer)   # reads colour and kind only: the first red block
    wrong = ignores["the red block right of the blue block"]
    assert not wrong.detector.right and not wrong.boxes.right
    assert wrong.boxes.best == (0,)   # the look-alike's own box, not the target's (2)
    assert ignores["the red block left of the blue block"].detector.right
    summary = summarize(ignores.values())
    assert summary["all"]["n"] == 3 and summary["all"]["detector"] == pytest.approx(2 / 3)
    assert summary["relation"] == {"n": 2, "detector": 0.5, "boxes": 0.5,
                                   "detector_above_half": summary["relation"][
                                       "detector_above_half"], "boxes_above_half": 1.0}
    assert summary["attribute only"]["boxes"] == 1.0


def test_a_scene_is_its_positive_s_instruction_not_a_place_swapped_negative_s(tmp_path,
                                                                              tokenizer):
    root = make_toy_dataset(tmp_path / "toy", images=(0, 0, 2), places=True)
    dataset = MLUFIDataset(root, "test", make_config("tiny", region_features="cnn"), tokenizer,
                           size=None, place_swaps=1.0, progress=False)
    assert any(s.info.get("place_swapped") for s in dataset.samples)   # another box named
    scenes = score_scenes(PickingScorer(lambda text: [0, 0, 1, 1]), dataset, split="test",
                          checkpoint="stub", progress=False)
    told = {(s.image_file, s.object_index, s.instruction_index): s.instruction
            for s in dataset.samples if s.label == 1}
    assert {(s.image_file, s.object_index, s.instruction_index): s.instruction
            for s in scenes} == told
    assert len(scenes) == len(told)


def test_detector_top1_is_the_iou_rule_and_a_tie_is_right_only_if_all_tied_are():
    target = [0, 0, 10, 10]
    boxes = np.array([[0, 0, 10, 10], [1, 0, 10, 10], [50, 50, 60, 60]], np.float32)
    assert detector_outcome([0.8, 0.8, 0.1], boxes, target).right      # both on the target
    tie = detector_outcome([0.8, 0.1, 0.8], boxes, target)
    assert not tie.right and tie.best == (0, 2) and tie.above_half == 2
    assert not detector_outcome([0.1, 0.2, 0.9], boxes, target).right
    assert not detector_outcome([0.1, 0.1, 0.1], np.array([[0, 0, 4, 10]] * 3), target).right


def test_annotated_boxes_are_right_only_for_the_target_s_own_box():
    assert box_outcome([0.2, 0.9, 0.3], 1).right
    assert not box_outcome([0.9, 0.2, 0.3], 1).right
    assert not box_outcome([0.9, 0.9, 0.3], 1).right   # tied with a look-alike
    with pytest.raises(IndexError, match="target box 3 of 3"):
        box_outcome([0.2, 0.9, 0.3], 3)


def test_an_absent_object_is_right_only_when_no_region_passes_one_half():
    boxes = np.array([[0, 0, 10, 10], [50, 50, 60, 60]], np.float32)
    assert detector_outcome([0.3, 0.4], boxes, [0, 0, 10, 10], absent=True).right
    assert not detector_outcome([0.9, 0.4], boxes, [0, 0, 10, 10], absent=True).right
    assert box_outcome([0.2, 0.1], 0, absent=True).right
    assert not box_outcome([0.2, 0.6], 0, absent=True).right


def scene(id, info, right=True, above=1, domain="tabletop", boxes=True):
    outcome = SetOutcome(right=right, best=(0,), p=0.9, above_half=above)
    return ReferringScene(id=id, split="test", image_file="0.png", instruction="x",
                          object_index=0, instruction_index=0, domain=domain, info=info,
                          checkpoint="c", detector=outcome, boxes=outcome if boxes else None)


def test_groups_extremes_destinations_domains_and_the_mean_above_half():
    extreme = {"kinds": ["attribute", "location", "relation", "destination"],
               "needs_context": True, "relation": {"type": "leftmost", "anchors": []}}
    assert referring_groups(extreme) == ["all", "location", "relation", "needs context",
                                         "extreme", "destination"]
    assert referring_groups({"kinds": ["attribute"]}) == ["all", "attribute only"]
    assert referring_groups({}) == ["all"]
    scenes = [scene("a", extreme, right=False, above=3), scene("b", {"kinds": ["attribute"]},
                                                               above=0, domain="room")]
    summary = summarize(scenes)
    assert summary["all"] == {"n": 2, "detector": 0.5, "boxes": 0.5,
                              "detector_above_half": 1.5, "boxes_above_half": 1.5}
    assert summary["extreme"]["detector"] == 0.0 and summary["domain room"]["n"] == 1
    assert "domain tabletop" not in summarize(scenes[:1])   # one domain: no rows for it
    features_only = summarize([scene("c", {}, boxes=False)])["all"]
    assert features_only["boxes"] is None and features_only["detector"] == 1.0


def test_the_file_round_trips_and_compare_pairs_by_scene(tmp_path):
    a = [scene(f"s{k}", {"kinds": ["relation"] if k < 6 else ["attribute"]}) for k in range(8)]
    b = [scene(s.id, s.info, right="attribute" in s.info["kinds"]) for s in reversed(a)]
    write_scenes(tmp_path / "a.jsonl", a)
    write_scenes(tmp_path / "b.jsonl", b)
    assert read_scenes(tmp_path / "a.jsonl") == a
    sets = paired_top1(a, b)
    assert sets["detector"]["all"] == {"n": 8, "accuracy_a": 1.0, "accuracy_b": 0.25,
                                       "only_a": 6, "only_b": 0, "p": 2 / 2 ** 6}
    assert sets["boxes"]["attribute only"]["only_a"] == 0
    with pytest.raises(ValueError, match="1 only in the first"):
        paired_top1(a, b[1:])
    assert "boxes" not in paired_top1(a, [scene(s.id, s.info, boxes=False) for s in a])
    (tmp_path / "bad.jsonl").write_text('{"kind": "top1", "id": "x"}\n')
    with pytest.raises(ValueError, match="bad.jsonl line 1: a top-1 record lacks"):
        read_scenes(tmp_path / "bad.jsonl")


def test_eval_prints_and_writes_top1_and_compare_reads_it(tmp_path, capsys):
    data = tmp_path / "synth"
    made = subprocess.run([sys.executable, "-m", "core_model.cli", "synth", "--domain",
                           "tabletop", "--out", str(data), "--images", "2", "--seed", "3",
                           "--split-fractions", "0,0,1", "--quiet"], capture_output=True,
                          text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    common = ["eval", "--checkpoint", str(BUNDLED_DEMO), "--data", str(data), "--size", "8",
              "--predictions", str(tmp_path / "p.jsonl")]
    assert main(common + ["--no-top1"]) == 0
    plain = capsys.readouterr().out
    assert "top-1" not in plain and not (tmp_path / "top1-test.jsonl").exists()
    assert main(common) == 0
    text = capsys.readouterr().out
    assert text.startswith(plain.split("predictions:")[0])    # the paper's report, unchanged
    assert "top-1 (the best box" in text and "top-1 records:" in text
    records = read_scenes(tmp_path / "top1-test.jsonl")
    assert len(records) == 4 and len({r.id for r in records}) == 4   # 8 samples: 4 scenes
    temperature = Scorer.from_checkpoint(BUNDLED_DEMO).temperature
    for r in records:   # every candidate's logits, for `tdu record` to draw the scene from
        p = probabilities(np.array(r.detector.logits), temperature)
        assert p.max() == pytest.approx(r.detector.p, abs=1e-4)
        assert int(p.argmax()) in r.detector.best
    assert main(common + ["--json", "--top1-out", str(tmp_path / "t.jsonl")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["top1"]["all"]["n"] == 4 and out["top1_records"] == str(tmp_path / "t.jsonl")
    assert main(common + ["--json", "--no-top1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["metrics", "by_kind", "by_candidate", "temperature", "predictions",
                         "spelling"]
    assert out["spelling"] == {"mended": 0}        # the shipped model carries a lexicon
    assert main(common + ["--json", "--no-top1", "--no-spelling"]) == 0
    assert json.loads(capsys.readouterr().out)["spelling"] is None

    assert main(["compare", str(tmp_path / "t.jsonl"), str(tmp_path / "top1-test.jsonl")]) == 0
    compared = capsys.readouterr().out
    assert "top-1 on the detector regions:" in compared and "annotated boxes" in compared
    assert " 0       0  1" in compared   # the same model twice: no discordant scene, p 1
    assert main(["compare", str(tmp_path / "t.jsonl"), str(tmp_path / "p.jsonl")]) == 2
    assert "give two of the same kind" in capsys.readouterr().err
