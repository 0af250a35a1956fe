"""Temperature scaling: it finds known over-confidence and lowers ECE, it never changes a decision
or a ranking, checkpoints carry it (T = 1 when they do not), and `tdu calibrate` writes it."""

import json

import cv2
import numpy as np
import pytest
import torch

from core_model import Scorer
from core_model.cli import main
from core_model.model.checkpoint import (
    CheckpointError,
    load_checkpoint,
    read_meta,
    save_checkpoint,
    temperature_of,
    write_temperature,
)
from core_model.scoring.calibration import (
    ECE_BINS,
    fit_temperature,
    margins,
    nll,
    probabilities,
    reliability,
)
from drawing.reliability import reliability_diagram

from .conftest import random_scene
from .test_train import micro_config, recipe
from .toydata import make_toy_dataset


def calibrated_logits(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two-way logits whose p is the true frequency of the label (calibrated by construction)."""
    rng = np.random.default_rng(seed)
    margin = rng.normal(0, 2, n)
    labels = (rng.random(n) < 1 / (1 + np.exp(-margin))).astype(int)
    return np.stack([np.zeros(n), margin], axis=1), labels


@pytest.mark.parametrize("scale", [3.0, 0.4])
def test_fit_finds_the_scale_and_lowers_ece_on_held_out_pairs(scale):
    fit_logits, fit_labels = calibrated_logits(4000, seed=0)
    test_logits, test_labels = calibrated_logits(4000, seed=1)
    t = fit_temperature(fit_logits * scale, fit_labels)
    assert t == pytest.approx(scale, rel=0.1)   # over-confident (scale > 1) gives T > 1
    assert nll(fit_logits * scale, fit_labels, t) < nll(fit_logits * scale, fit_labels)
    before = reliability(probabilities(test_logits * scale), test_labels)
    after = reliability(probabilities(test_logits * scale, t), test_labels)
    assert before.ece > 0.05 and after.ece < 0.5 * before.ece
    assert after.ece < 0.03


def test_ece_counts_by_hand():
    # confidences 0.9, 0.9 (one right), 0.7 (right), 0.6 (wrong: p = 0.4 says "not target")
    rel = reliability(np.array([0.9, 0.9, 0.7, 0.4]), np.array([1, 0, 1, 1]), bins=5)
    assert rel.counts.tolist() == [0, 0, 1, 1, 2]
    np.testing.assert_allclose(rel.accuracy[2:], [0.0, 1.0, 0.5])
    assert rel.ece == pytest.approx((0.6 + 0.3 + 2 * 0.4) / 4)
    assert np.isnan(rel.accuracy[0]) and len(reliability(np.array([0.5]), [0]).counts) == 15


def test_temperature_keeps_every_argmax_decision_and_ranking():
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 8, (500, 2)).astype(np.float32)
    logits[:5] = [[0, 30], [0, 31], [0, 32], [0, 29.5], [0, 40]]  # p rounds to 1 at T = 1
    base = probabilities(logits)
    for t in (0.05, 0.5, 1.0, 3.0, 50.0):
        p = probabilities(logits, t)
        assert np.array_equal(p > 0.5, logits.argmax(1) == 1)
        assert np.array_equal(p > 0.5, base > 0.5)
        # candidates ordered by p are ordered by margin: no two swap at any temperature
        order = np.argsort(-margins(logits), kind="stable")
        assert (np.diff(p[order]) <= 0).all()
    np.testing.assert_allclose(probabilities(logits, 2.0),   # softmax(logits / T)[:, 1]
                               torch.from_numpy(logits / 2).double().softmax(-1)[:, 1].numpy(),
                               rtol=1e-12, atol=1e-15)


def test_bad_inputs_say_what_is_wrong():
    with pytest.raises(ValueError, match="finite number > 0"):
        probabilities(np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError, match=r"\[N, 2\]"):
        fit_temperature(np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="T -> 0"):   # every pair right
        fit_temperature(np.array([[0.0, 2.0], [2.0, 0.0]]), np.array([1, 0]))
    with pytest.raises(ValueError, match="T -> infinity"):   # margins against the labels
        fit_temperature(np.array([[0.0, 2.0], [0.0, 1.0]]), np.array([0, 1]))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        reliability(np.array([1.5]), np.array([1]))


@pytest.fixture()
def checkpoint(tmp_path, tiny_model, tokenizer):
    return save_checkpoint(tmp_path / "ckpt", tiny_model, tokenizer)


def test_old_checkpoint_means_t_1_and_a_calibrated_one_scores_with_its_t(checkpoint):
    scene = random_scene(6, 16, seed=3)   # the tiny config reads 16-d features
    old = Scorer.from_checkpoint(checkpoint)
    assert "temperature" not in read_meta(checkpoint) and old.temperature == 1.0
    before = old.score(scene, "grab the red cup")
    write_temperature(checkpoint, 2.5, {"split": "validation"})
    calibrated = Scorer.from_checkpoint(checkpoint)
    assert calibrated.temperature == 2.5 and temperature_of(load_checkpoint(checkpoint)[2]) == 2.5
    after = calibrated.score(scene, "grab the red cup")
    np.testing.assert_array_equal(after.logits, before.logits)
    np.testing.assert_allclose(after.probs, probabilities(before.logits, 2.5))
    assert not np.allclose(after.probs, before.probs)
    assert after.ranked() == before.ranked() and after.best == before.best
    assert np.array_equal(after.probs > 0.5, before.probs > 0.5)


def test_a_bad_stored_temperature_is_refused_at_load(checkpoint):
    meta = json.loads((checkpoint / "config.json").read_text())
    (checkpoint / "config.json").write_text(json.dumps({**meta, "temperature": -1}))
    with pytest.raises(CheckpointError, match="temperature"):
        load_checkpoint(checkpoint)


def test_diagram_draws_a_bar_per_filled_bin_at_its_accuracy():
    rel = reliability(np.array([0.95] * 8 + [0.65] * 4), np.array([1] * 4 + [0] * 4 + [1] * 4))
    img = reliability_diagram(rel.edges, rel.accuracy, rel.counts, rel.ece, title="t")
    assert img.shape == (480, 480, 3) and img.dtype == np.uint8
    left, right, top, bottom = 52, 464, 40, 436

    def at(conf, acc):
        return img[int(bottom - acc * (bottom - top)), int(left + conf * (right - left))]

    bar = np.array([70, 110, 200])
    assert np.array_equal(at(0.96, 0.45), bar) and not np.array_equal(at(0.96, 0.55), bar)
    assert np.array_equal(at(0.64, 0.95), bar)          # accuracy 1 in the 0.6-0.67 bin
    assert not np.array_equal(at(0.3, 0.1), bar)        # an empty bin has no bar
    with pytest.raises(ValueError, match="edges"):
        reliability_diagram(rel.edges[:-1], rel.accuracy, rel.counts, rel.ece)


def test_cli_fits_stores_and_draws_then_refuses_a_second_fit_unless_told(tmp_path, capsys):
    from core_model.training.train import train
    data = make_toy_dataset(tmp_path / "toy")
    train(data, tmp_path / "run", micro_config(head_source="target"),
          recipe(steps=150, batch_size=16, eval_every=150, log_every=50, warmup=0.1),
          progress=False)
    best = tmp_path / "run" / "best"
    assert main(["eval", "--checkpoint", str(tmp_path / "run"), "--data", str(data),
                 "--size", "all", "--json"]) == 0
    plain = json.loads(capsys.readouterr().out)
    assert plain["temperature"] == 1.0

    assert main(["calibrate", "--checkpoint", str(tmp_path / "run"), "--data", str(data),
                 "--size", "all", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    t = read_meta(best)["temperature"]
    assert t == result["temperature"] > 0 and t != 1.0
    assert read_meta(best)["calibration"]["ece_bins"] == ECE_BINS
    assert result["validation_nll"]["after"] <= result["validation_nll"]["before"]
    for when in ("before", "after"):
        png = cv2.imread(str(best / f"reliability-test-{when}.png"))
        assert png is not None and png.shape == (480, 480, 3)

    assert main(["eval", "--checkpoint", str(best), "--data", str(data), "--size", "all",
                 "--json"]) == 0
    scaled = json.loads(capsys.readouterr().out)
    assert scaled["temperature"] == t and scaled["metrics"] == plain["metrics"]

    assert main(["calibrate", "--checkpoint", str(best), "--data", str(data),
                 "--size", "all"]) == 2
    assert "already calibrated" in capsys.readouterr().err and read_meta(best)["temperature"] == t
    assert main(["calibrate", "--checkpoint", str(best), "--data", str(data), "--size", "all",
                 "--overwrite"]) == 0
    out = capsys.readouterr().out
    assert "replaced temperature" in out
    assert read_meta(best)["temperature"] == pytest.approx(t, rel=1e-6)  # fitted from raw logits
