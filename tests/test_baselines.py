"""Table II's comparisons: each builds, trains a few steps and is scored by `tdu eval`."""

import json
import subprocess
import sys

import pytest
import torch

from core_model import Scorer
from core_model.model.architectures import MTCM, LateFusion, build_model
from core_model.model.checkpoint import load_checkpoint
from core_model.training.train import train

from .conftest import random_scene
from .test_train import micro_config, recipe
from .toydata import make_toy_dataset


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy"), images=(8, 3, 3))


@pytest.mark.parametrize("architecture, cls", [("mtcm", MTCM), ("late-fusion", LateFusion)])
def test_baseline_trains_and_is_scored_by_tdu_eval(toy, tmp_path, architecture, cls):
    cfg = micro_config(architecture=architecture)
    assert isinstance(build_model(cfg), cls)
    summary = train(toy, tmp_path / "run", cfg, recipe(steps=6, eval_every=6), progress=False)
    assert summary["steps"] == 6
    model, _, _ = load_checkpoint(tmp_path / "run" / "best")
    assert isinstance(model, cls)
    out = subprocess.run([sys.executable, "-m", "core_model.cli", "eval", "--checkpoint",
                          str(tmp_path / "run" / "best"), "--data", str(toy), "--size", "all",
                          "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["metrics"]["n"] > 0


def test_late_fusion_never_lets_the_transformer_see_the_target(tokenizer):
    """Which region is the target changes the late branch only, never the transformer."""
    from core_model.model.batching import scene_batch
    torch.manual_seed(0)
    model = build_model(micro_config(architecture="late-fusion")).eval()
    scorer = Scorer(model, tokenizer)
    prepared = scorer.prepare(random_scene(5, 32))
    ids = tokenizer.tokenize("grab the cup").ids
    a = scene_batch(ids, prepared.regions, prepared.region_loc, [0], regions_encoded=True)
    b = scene_batch(ids, prepared.regions, prepared.region_loc, [3], regions_encoded=True)
    assert torch.equal(model.encode(a)[0], model.encode(b)[0])
    assert not torch.equal(model(a).logits, model(b).logits)
    with pytest.raises(ValueError, match="td-uniter"):
        scorer.score(prepared, "grab the cup", attention=True)


def test_mtcm_has_no_attention_to_show(tokenizer):
    model = build_model(micro_config(architecture="mtcm")).eval()
    scorer = Scorer(model, tokenizer)
    assert scorer.score(random_scene(4, 32), "grab the cup").probs.shape == (4,)
    with pytest.raises(ValueError, match="td-uniter"):
        scorer.score(random_scene(4, 32), "grab the cup", attention=True)
