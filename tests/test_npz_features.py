"""Precomputed region features in UNITER's .npz layout: round trip, num_bb rule, refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from core_model.data.npz_features import (
    FeatureFileError,
    feature_path,
    num_bb,
    read_region_features,
    write_region_features,
)

W, H = 640, 480


def regions(k: int, seed: int = 0, dim: int = 2048):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, [W - 60, H - 60], (k, 2))
    boxes = np.concatenate([xy, xy + rng.uniform(10, 60, (k, 2))], 1).astype(np.float32)
    feats = rng.normal(size=(k, dim)).astype(np.float32)
    conf = rng.uniform(0, 1, k).astype(np.float32)
    soft = rng.dirichlet(np.ones(1601), k).astype(np.float32)
    return boxes, feats, conf, soft


def uniter_file(path: Path, k: int = 36, **override) -> Path:
    """A file as BUTD-UNITER's generate_npz writes it: no image size, all float16."""
    boxes, feats, conf, soft = regions(k)
    n = boxes / [W, H, W, H]
    fields = {"features": feats.astype(np.float16), "conf": conf.astype(np.float16),
              "norm_bb": np.concatenate([n, n[:, 2:3] - n[:, :1], n[:, 3:4] - n[:, 1:2]],
                                        1).astype(np.float16),
              "soft_labels": soft.astype(np.float16)}
    fields.update(override)
    np.savez_compressed(path, **{k: v for k, v in fields.items() if v is not None})
    return path


def test_round_trip_sorts_by_confidence_and_converts_to_float32(tmp_path: Path):
    boxes, feats, conf, soft = regions(30)
    conf[:] = np.linspace(0.05, 0.95, 30)[np.random.default_rng(1).permutation(30)]
    path = write_region_features(tmp_path / "12.npz", boxes, feats, conf, W, H, soft)
    with np.load(path) as raw:
        assert raw["features"].dtype == np.float16 and raw["norm_bb"].shape == (30, 6)
        assert raw["soft_labels"].shape == (30, 1601)
    r = read_region_features(path)                          # size from image_w / image_h
    assert (r.width, r.height) == (W, H)
    keep = num_bb(conf)
    assert len(r) == keep == int((conf > 0.2).sum())
    order = np.argsort(-conf)[:keep]
    assert r.features.dtype == np.float32 and r.features.shape == (keep, 2048)
    np.testing.assert_allclose(r.boxes, boxes[order], atol=0.5)   # float16 norm_bb
    np.testing.assert_allclose(r.features, feats[order], atol=5e-3, rtol=1e-3)
    np.testing.assert_allclose(r.conf, conf[order], atol=1e-3)
    assert np.all(np.diff(r.conf) <= 0)
    np.testing.assert_allclose(r.soft_labels, soft[order], atol=1e-3)
    assert not list(tmp_path.glob("*.tmp*"))


@pytest.mark.parametrize("confident, k, expected", [(3, 50, 10), (40, 50, 40), (120, 150, 100),
                                                    (0, 6, 6)])
def test_num_bb_rule(confident: int, k: int, expected: int):
    conf = np.r_[np.full(confident, 0.9), np.full(k - confident, 0.1)]
    assert num_bb(conf) == expected


def test_uniter_file_needs_the_image_size(tmp_path: Path):
    path = uniter_file(tmp_path / "7.npz")
    r = read_region_features(path, width=W, height=H, expected_dim=2048)
    assert r.features.shape[1] == 2048 and r.boxes.max() <= W
    with pytest.raises(FeatureFileError, match="no image size"):
        read_region_features(path)


def test_butd_pixel_boxes_are_used_and_checked(tmp_path: Path):
    boxes, *_ = regions(36)
    path = uniter_file(tmp_path / "a.npz", boxes=boxes, image_w=W, image_h=H)
    r = read_region_features(path)
    with np.load(path) as raw:
        order = np.argsort(-raw["conf"].astype(np.float32), kind="stable")[:len(r)]
    np.testing.assert_array_equal(r.boxes, boxes[order])           # exact: pixels win
    shifted = boxes + [30, 0, 30, 0]
    with pytest.raises(FeatureFileError, match="'boxes' and 'norm_bb' disagree"):
        read_region_features(uniter_file(tmp_path / "b.npz", boxes=shifted.clip(0, W - 1),
                                         image_w=W, image_h=H))


BAD = [
    ({"features": None}, "missing field 'features'"),
    ({"conf": None}, "missing field 'conf'"),
    ({"norm_bb": None}, "missing field 'norm_bb'"),
    ({"features": np.zeros((36, 2048, 1), np.float16)}, "'features' must be a numeric array"),
    ({"features": np.zeros((0, 2048), np.float16), "conf": np.zeros(0),
      "norm_bb": np.zeros((0, 6)), "soft_labels": None}, "no regions"),
    ({"features": np.zeros((36, 1024), np.float16)}, "dimension 1024; the model expects 2048"),
    ({"features": np.full((36, 2048), np.nan, np.float16)}, "'features' has NaN"),
    ({"conf": np.ones(35, np.float16)}, "'conf' has 35 rows but 'features' has 36"),
    ({"soft_labels": np.ones((30, 1601), np.float16)}, "'soft_labels' has 30 rows"),
    ({"norm_bb": np.ones((36, 4), np.float16)}, "'norm_bb' must be a numeric array of shape"),
    ({"norm_bb": np.tile(np.array([0.5, 0.5, 1.2, 0.9, 0.7, 0.4], np.float16), (36, 1))},
     "'norm_bb' row 0 .* lies outside the 640x480 image"),
    ({"norm_bb": np.tile(np.array([0.5, 0.5, 0.5, 0.9, 0, 0.4], np.float16), (36, 1))},
     "no area"),
    ({"conf": np.array(["x"] * 36)}, "'conf' must be a numeric array"),
    ({"image_w": np.int64(800), "image_h": np.int64(600)}, "says the image is 800x600"),
    ({"image_w": np.array([1.5]), "image_h": np.int64(600)}, "single integers"),
]


@pytest.mark.parametrize("override, message", BAD)
def test_bad_files_are_refused_naming_file_and_field(tmp_path: Path, override: dict,
                                                     message: str):
    path = uniter_file(tmp_path / "5.npz", **override)
    with pytest.raises(FeatureFileError, match=message) as info:
        read_region_features(path, width=W, height=H, expected_dim=2048)
    assert str(path) in str(info.value)


def test_unreadable_files(tmp_path: Path):
    with pytest.raises(FeatureFileError, match="not found"):
        read_region_features(tmp_path / "none.npz", width=W, height=H)
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(FeatureFileError, match="not a readable .npz"):
        read_region_features(tmp_path / "junk.npz", width=W, height=H)
    np.save(tmp_path / "single.npy", np.zeros(3))
    with pytest.raises(FeatureFileError, match="not a readable .npz"):
        read_region_features(tmp_path / "single.npy", width=W, height=H)
    np.savez(tmp_path / "pickled.npz", features=np.array([{"a": 1}], dtype=object))
    with pytest.raises(FeatureFileError, match="not a readable .npz"):
        read_region_features(tmp_path / "pickled.npz", width=W, height=H)


def test_writer_refuses_inconsistent_input(tmp_path: Path):
    boxes, feats, conf, _ = regions(12)
    with pytest.raises(FeatureFileError, match="same K"):
        write_region_features(tmp_path / "x.npz", boxes, feats[:5], conf, W, H)
    with pytest.raises(FeatureFileError, match="float16 range"):
        write_region_features(tmp_path / "x.npz", boxes, feats * 1e6, conf, W, H)
    assert not list(tmp_path.iterdir())


def test_feature_path_uses_the_image_stem(tmp_path: Path):
    assert feature_path(tmp_path, "12.png") == tmp_path / "12.npz"
    assert feature_path(tmp_path, "sub/3.jpg") == tmp_path / "3.npz"
