"""Region proposals: the simulated detector's statistics and the OpenCV proposer's recall."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core_model.data.boxes import iou_matrix
from core_model.data.pfnpic import load_split
from core_model.data.proposals import (
    MAX_REGIONS,
    DetectorSim,
    propose_regions,
    recall,
    simulate_detections,
)
from core_model.data.scene import load_image

FIXTURES = Path(__file__).parent / "fixtures"
REAL = json.loads((FIXTURES / "real_photo_boxes.json").read_text())
# Measured with the defaults (the default cap, MAX_REGIONS = 100; bench/bench_proposals.py,
# docs/benchmarks.md): 19 of the 21 annotated objects (0.905). The margin lets two more go
# before this fails.
REAL_PHOTO_RECALL_FLOOR = 17 / 21
# Generated tabletop scenes, seed 3, 4 images: 81 of 84 objects (0.964) at the default cap;
# the margin lets three more go. This small set is easier than most: 30-image sets of seeds
# 11, 21, 31 and 41 give 0.906-0.938 (docs/benchmarks.md).
GENERATED_RECALL_FLOOR = 78 / 84
# The requirement: recall >= 0.9 on generated scenes at the default cap. Seed 3, 10 images:
# 186 of 199 objects (0.935); 0.9 is 180, so six more may go before this fails.
GENERATED_RECALL_TARGET = 0.9


def scenes(count: int, seed: int = 0):
    """Tabletop-like layouts in a 640x480 image: 5-24 objects of 30-100 px, one per 105 px grid
    cell, so neighbours may touch but rarely overlap."""
    rng = np.random.default_rng(seed)
    cells = np.array([(x, y) for x in range(6) for y in range(4)]) * 105 + 5
    for _ in range(count):
        n = int(rng.integers(5, 25))
        wh = rng.uniform(30, 100, (n, 2))
        xy = cells[rng.permutation(len(cells))[:n]] + rng.uniform(0, 1, (n, 2)) * (105 - wh)
        yield np.concatenate([xy, xy + wh], 1)


def test_simulated_detections_are_deterministic_valid_and_sorted():
    gt = next(scenes(1))
    a = simulate_detections(gt, 640, 480, seed=3)
    b = simulate_detections(gt, 640, 480, seed=3)
    np.testing.assert_array_equal(a.boxes, b.boxes)
    assert a.kinds == b.kinds
    assert not np.array_equal(a.boxes, simulate_detections(gt, 640, 480, seed=4).boxes)
    assert a.boxes.dtype == np.float32 and a.boxes.shape == (len(a), 4)
    assert (a.boxes[:, :2] >= 0).all() and (a.boxes[:, 2] <= 640).all()
    assert (a.boxes[:, 3] <= 480).all()
    assert ((a.boxes[:, 2:] - a.boxes[:, :2]) >= 2).all()
    assert np.all(np.diff(a.scores) <= 0) and ((a.scores > 0) & (a.scores < 1)).all()
    assert 10 <= len(a) <= 100


def test_simulated_detector_keeps_most_objects_and_makes_realistic_errors():
    hit = total = band = boxes = 0
    kinds: set[str] = set()
    for i, gt in enumerate(scenes(60)):
        det = simulate_detections(gt, 640, 480, seed=i)
        iou = iou_matrix(det.boxes, gt)
        hit += int((iou.max(axis=0) > 0.7).sum())
        total += len(gt)
        best = iou.max(axis=1)
        band += int(((best >= 0.3) & (best <= 0.7)).sum())
        boxes += len(det)
        kinds |= set(det.kinds)
        background = np.array([k == "background" for k in det.kinds])
        assert (best[background] < 0.3).all()
    assert 0.85 <= hit / total <= 0.95
    assert 0.2 <= band / boxes <= 0.5
    assert kinds == {"object", "loose", "duplicate", "merged", "background"}


def test_simulated_detector_pads_and_caps_like_uniter():
    empty = simulate_detections(np.zeros((0, 4)), 320, 240, seed=1)
    assert len(empty) == 10 and set(empty.kinds) == {"background"}
    one = simulate_detections(np.array([[10, 10, 60, 50]]), 320, 240, seed=1)
    assert len(one) == 10
    crowd = simulate_detections(np.concatenate(list(scenes(4))), 640, 480, seed=1,
                                sim=DetectorSim(loose_per_object=2.0))
    assert len(crowd) == 100


def test_recall():
    gt = np.array([[0, 0, 10, 10], [20, 20, 40, 40]])
    assert recall(np.array([[0, 0, 10, 10]]), gt) == 0.5
    assert recall(np.array([[0, 0, 10, 10], [22, 22, 40, 40]]), gt) == 1.0
    assert recall(np.array([[0, 0, 10, 10], [22, 22, 40, 40]]), gt, iou=0.9) == 0.5
    assert recall(np.zeros((0, 4)), gt) == 0.0
    with pytest.raises(ValueError, match="at least one ground-truth box"):
        recall(gt, np.zeros((0, 4)))


@pytest.mark.skipif(not Path(REAL["image"]).is_file(), reason="the real PFN-PIC photo is absent")
def test_proposer_recall_on_the_real_photo():
    image = load_image(REAL["image"])
    gt = np.array(list(REAL["boxes"].values()), np.float32)
    assert image.shape[:2] == (REAL["height"], REAL["width"])
    det = propose_regions(image)
    assert len(det) <= MAX_REGIONS and np.all(np.diff(det.scores) <= 0)
    assert (det.boxes[:, :2] >= 0).all() and (det.boxes[:, 2] <= REAL["width"]).all()
    assert recall(det.boxes, gt) >= REAL_PHOTO_RECALL_FLOOR


def generated_recall(root: Path, images: int, seed: int) -> tuple[int, int]:
    """(objects found at IoU >= 0.5 with the default cap, objects) over generated scenes (the
    ranking was fitted on seeds 5, 7 and 13, none of the seeds used here)."""
    from core_model.data.synth import generate
    generate("tabletop", root, images=images, seed=seed, progress=False)
    found = total = 0
    for split in ("train", "validation", "test"):
        for record in load_split(root, split).records:
            det = propose_regions(load_image(record.image_path))
            assert len(det) <= MAX_REGIONS
            found += round(recall(det.boxes, record.gt_boxes) * len(record.objects))
            total += len(record.objects)
    return found, total


@pytest.mark.slow
def test_proposer_recall_on_generated_tabletop_scenes(tmp_path: Path):
    found, total = generated_recall(tmp_path, images=4, seed=3)
    assert total == 84
    assert found / total >= GENERATED_RECALL_FLOOR


@pytest.mark.slow
def test_proposer_meets_the_recall_target_on_generated_tabletop_scenes(tmp_path: Path):
    found, total = generated_recall(tmp_path, images=10, seed=3)
    assert total == 199
    assert found / total >= GENERATED_RECALL_TARGET, f"{found} of {total}"


def test_proposer_finds_every_object_of_the_fixture_scenes():
    for record in load_split(FIXTURES / "pfnpic_mini", "train", val_images=0).records:
        det = propose_regions(load_image(record.image_path), max_regions=20)
        assert recall(det.boxes, record.gt_boxes, iou=0.7) == 1.0, record.image_file


def test_proposer_on_a_blank_image_returns_the_whole_image():
    det = propose_regions(np.full((120, 160, 3), 230, np.uint8))
    np.testing.assert_array_equal(det.boxes, [[0, 0, 160, 120]])


def test_proposer_refuses_bad_input():
    with pytest.raises(ValueError, match="uint8 RGB"):
        propose_regions(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="uint8 RGB"):
        propose_regions(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(ValueError, match="max_regions"):
        propose_regions(np.zeros((10, 10, 3), np.uint8), max_regions=0)
