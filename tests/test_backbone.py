"""Region features from a local vision model: tiny ViTs and ResNets with random weights, saved
to a temporary folder by the test, stand in for the CLIP, DINOv2 and ResNet folders users have."""

import json

import numpy as np
import pytest
import torch

from core_model.cli import main
from core_model.data.npz_features import feature_path, read_region_features
from core_model.data.scene import Scene
from core_model.model.backbone import BackboneError, VisionBackbone, pool_boxes
from core_model.model.checkpoint import CheckpointError, load_checkpoint
from core_model.scoring.scorer import Scorer

from .toydata import make_toy_dataset

MICRO = ["--config", "tiny", "--set", "max_text_len=16", "--set", "hidden_size=32",
         "--set", "num_heads=2", "--set", "intermediate_size=64"]


def save_vit(folder, layers=2, local=False):
    from transformers import ViTConfig, ViTModel
    torch.manual_seed(0)
    model = ViTModel(ViTConfig(hidden_size=32, num_hidden_layers=layers, num_attention_heads=2,
                               intermediate_size=64, image_size=64, patch_size=8),
                     add_pooling_layer=False)
    if local:  # no layers, no positions: each patch's feature depends on its own pixels only
        model.embeddings.position_embeddings.data.zero_()
    model.save_pretrained(folder)
    return folder


def save_resnet(folder):
    from transformers import ResNetConfig, ResNetModel
    torch.manual_seed(0)
    ResNetModel(ResNetConfig(embedding_size=8, hidden_sizes=[8, 16], depths=[1, 1],
                             layer_type="basic")).save_pretrained(folder)
    return folder


@pytest.fixture(scope="module")
def vit(tmp_path_factory):
    return save_vit(tmp_path_factory.mktemp("vit"))


@pytest.fixture(scope="module")
def resnet(tmp_path_factory):
    return save_resnet(tmp_path_factory.mktemp("resnet"))


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy"), images=(6, 2, 2))


@pytest.fixture(scope="module")
def vit_run(toy, vit, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "vit"
    assert main(["train", "--data", str(toy), *MICRO, "--backbone", str(vit), "--out", str(out),
                 "--steps", "4", "--batch-size", "8", "--eval-every", "4", "--sizes", "all",
                 "--precision", "fp32", "--no-progress"]) == 0
    return out


def smooth_image(height, width, seed=0):
    """Blocks of colour, so neighbouring cells of a feature map are alike and far ones not."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (height // 16, width // 16, 3)).astype(np.uint8)
    return np.kron(small, np.ones((16, 16, 1), np.uint8))


@pytest.mark.parametrize("make, dim", [(save_vit, 32), (save_resnet, 16)])
def test_features_have_one_row_per_box(make, dim, tmp_path):
    backbone = VisionBackbone(make(tmp_path / "model"))
    image = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    boxes = np.array([[0, 0, 160, 120], [10, 20, 40, 60], [100, 50, 103, 52]], np.float32)
    features = backbone.region_features(image, boxes)
    assert features.shape == (3, dim) and features.dtype == np.float32
    assert np.isfinite(features).all()
    assert backbone.identity["dim"] == dim and backbone.identity["name"] == "model"


def test_pooling_a_box_of_whole_cells_is_their_mean():
    """One bilinear sample per cell spanned, at the cell centres: exact for aligned boxes."""
    feature_map = torch.randn(5, 6, 8)
    boxes = torch.tensor([[0.0, 0.0, 1.0, 1.0], [1 / 8, 2 / 6, 4 / 8, 5 / 6]])
    pooled = pool_boxes(feature_map, boxes)
    assert torch.allclose(pooled[0], feature_map.mean((1, 2)), atol=1e-6)
    assert torch.allclose(pooled[1], feature_map[:, 2:5, 1:4].mean((1, 2)), atol=1e-6)


def test_a_box_pools_what_its_crop_pools_where_features_are_local(tmp_path):
    """A ViT without layers or positions computes each patch's feature from its own pixels: a
    box on the patch grid then pools, on the whole image's map, exactly what the crop's whole
    map pools (any attention layer or position embedding breaks this, so it is the case to test
    the pooling's geometry on)."""
    backbone = VisionBackbone(save_vit(tmp_path / "local", layers=0, local=True))
    image = smooth_image(96, 128)
    box = np.array([[16, 24, 64, 72]], np.float32)            # 6 x 6 patches of 8 px
    crop = image[24:72, 16:64]
    whole = backbone.region_features(image, box)
    cropped = backbone.region_features(crop, np.array([[0, 0, 48, 48]], np.float32))
    np.testing.assert_allclose(whole, cropped, atol=1e-5)


def test_a_box_pools_nearly_what_its_crop_pools_in_a_conv_net(resnet):
    """In a conv net with padding the crop's map is the image's map cut at the box, except in a
    band at the crop's border, whose cells see zero padding where the image had pixels (the
    receptive field is some 4 cells of 8 px here). The pooled features then differ by the
    band's share of the box at most times its cells' difference: under 10 % for a box of
    40 x 24 cells (a random net; a trained one has a larger receptive field)."""
    backbone = VisionBackbone(resnet)
    image = smooth_image(320, 448)
    box = [64, 64, 384, 256]                                      # on the 8 px cell grid
    crop = image[box[1]:box[3], box[0]:box[2]]
    with torch.no_grad():
        whole_map = backbone.feature_map(backbone.pixels(image))[:, 8:32, 8:48]
        crop_map = backbone.feature_map(backbone.pixels(crop))
    assert crop_map.shape == whole_map.shape == (16, 24, 40)
    torch.testing.assert_close(crop_map[:, 4:-4, 4:-4], whole_map[:, 4:-4, 4:-4],
                               atol=1e-5, rtol=1e-5)
    pooled = backbone.region_features(image, np.array([box], np.float32))[0]
    cropped = backbone.region_features(crop, np.array([[0, 0, 320, 192]], np.float32))[0]
    np.testing.assert_allclose(pooled, whole_map.mean((1, 2)).numpy(), atol=1e-5)
    assert np.linalg.norm(pooled - cropped) / np.linalg.norm(cropped) < 0.1


def test_a_folder_that_is_no_vision_model_is_refused(tmp_path):
    from transformers import BertConfig, BertModel
    with pytest.raises(BackboneError, match="no such folder"):
        VisionBackbone(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BackboneError, match="no config.json"):
        VisionBackbone(tmp_path / "empty")
    BertModel(BertConfig(hidden_size=16, num_hidden_layers=1, num_attention_heads=2,
                         intermediate_size=32, vocab_size=50)).save_pretrained(tmp_path / "bert")
    with pytest.raises(BackboneError, match="holds a bert model, which does not read images"):
        VisionBackbone(tmp_path / "bert")


def test_training_pools_each_image_once_and_eval_reuses_the_cache(toy, vit, tmp_path,
                                                                   monkeypatch):
    calls = []
    original = VisionBackbone.feature_map
    monkeypatch.setattr(VisionBackbone, "feature_map",
                        lambda self, pixels: calls.append(1) or original(self, pixels))
    assert main(["train", "--data", str(toy), *MICRO, "--backbone", str(vit),
                 "--out", str(tmp_path / "run"), "--steps", "6", "--batch-size", "8",
                 "--eval-every", "3", "--sizes", "all", "--precision", "fp32",
                 "--no-progress"]) == 0
    assert len(calls) == 10        # 6 + 2 + 2 images, each once, for 6 steps and 2 evaluations
    meta = json.loads((tmp_path / "run" / "best" / "config.json").read_text())
    assert meta["model"]["region_features"] == "backbone"
    assert meta["region_features"]["backbone"]["dim"] == 32
    assert main(["eval", "--checkpoint", str(tmp_path / "run" / "best"), "--data", str(toy),
                 "--size", "all", "--backbone", str(vit), "--no-top1"]) == 0
    assert len(calls) == 12        # the test split's two images, once
    assert main(["eval", "--checkpoint", str(tmp_path / "run" / "best"), "--data", str(toy),
                 "--size", "all", "--backbone", str(vit)]) == 0
    assert len(calls) == 18        # again once, then the top-1 pass: each image per box set


def test_a_checkpoint_refuses_another_backbone_or_none(vit_run, vit, resnet, toy, capsys):
    with pytest.raises(CheckpointError, match=r"trained on the vision backbone vit0 \(vit, "
                                              r".*--backbone .*resnet0 is resnet0 \(resnet"):
        load_checkpoint(vit_run / "best", backbone=VisionBackbone(resnet))
    with pytest.raises(CheckpointError, match="pass --backbone DIR"):
        load_checkpoint(vit_run / "best")
    assert main(["eval", "--checkpoint", str(vit_run / "best"), "--data", str(toy),
                 "--backbone", str(resnet)]) == 2
    assert "vit0 (vit, config" in capsys.readouterr().err


def test_the_scorer_pools_a_new_image_through_the_backbone(vit_run, vit):
    scorer = Scorer.from_checkpoint(vit_run / "best", backbone=vit)
    image = smooth_image(120, 160)
    scene = Scene(boxes=[[0, 0, 50, 60], [60, 20, 150, 110]], image=image)
    result = scorer.score(scene, "grab the red block", attention=True)
    assert result.probs.shape == (2,) and np.isfinite(result.probs).all()
    with pytest.raises(CheckpointError, match="not of a vision backbone"):
        Scorer.default(backbone=vit)


def test_a_trainable_last_stage_trains_and_comes_back_with_the_checkpoint(toy, vit, tmp_path):
    out = tmp_path / "run"
    assert main(["train", "--data", str(toy), *MICRO, "--backbone", str(vit),
                 "--backbone-trainable", "--out", str(out), "--steps", "3", "--batch-size", "8",
                 "--eval-every", "3", "--sizes", "all", "--precision", "fp32", "--lr", "1e-2",
                 "--no-progress"]) == 0
    model, _, _ = load_checkpoint(out / "latest", backbone=VisionBackbone(vit))
    fresh = VisionBackbone(vit)
    stage = {id(m): n for n, m in fresh.model.named_modules()}[id(fresh.last_stage())] + "."
    before = fresh.model.state_dict()
    after = model.region_encoder.backbone.model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])
               and not k.startswith("pooler.")}   # not in the folder: drawn anew, never read
    assert changed and all(k.startswith(stage) for k in changed), changed
    saved = {k for k in model.state_dict() if k.startswith("region_encoder.stage.")}
    assert len(saved) == sum(k.startswith(stage) for k in before)


def test_tdu_features_writes_what_a_precomputed_model_reads(toy, vit, resnet, tmp_path, capsys):
    out = tmp_path / "features"
    assert main(["features", "--backbone", str(vit), "--data", str(toy), "--out", str(out),
                 "--no-progress"]) == 0
    assert "--set feature_dim=32" in capsys.readouterr().out
    regions = read_region_features(feature_path(out, "0.png"), expected_dim=32)
    assert regions.features.shape[1] == 32 and len(regions) >= 4
    assert main(["features", "--backbone", str(vit), "--data", str(toy), "--out", str(out),
                 "--no-progress"]) == 0
    assert "wrote 0 feature files (10 already there)" in capsys.readouterr().err
    assert main(["features", "--backbone", str(resnet), "--data", str(toy), "--out", str(out),
                 "--no-progress"]) == 2
    assert "choose another --out" in capsys.readouterr().err
    assert main(["train", "--data", str(toy), "--config", "tiny", "--set", "feature_dim=32",
                 "--features", str(out), "--out", str(tmp_path / "run"), "--steps", "2",
                 "--batch-size", "8", "--eval-every", "2", "--sizes", "all",
                 "--precision", "fp32", "--no-progress"]) == 0


def test_pretraining_reads_the_backbone_frozen(toy, vit, tmp_path):
    out = tmp_path / "pre"
    assert main(["pretrain", "--data", str(toy), *MICRO, "--backbone", str(vit), "--out", str(out),
                 "--steps", "4", "--batch-size", "8", "--mix", "itm:1,mlm:1,mrfr:1,mrc:1",
                 "--precision", "fp32", "--no-progress"]) == 0
    model, _, _ = load_checkpoint(out / "backbone", backbone=VisionBackbone(vit))
    assert model.config.backbone["model_type"] == "vit"
