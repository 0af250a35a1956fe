"""Checkpoints round-trip exactly, and every way they can fail to fit names the problem."""

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from core_model import Scorer, TargetDependentUniter, make_config
from core_model.model.checkpoint import (
    CheckpointError,
    load_checkpoint,
    resolve_checkpoint,
    save_checkpoint,
)

from .conftest import random_scene


@pytest.fixture()
def checkpoint(tmp_path, tiny_model, tokenizer):
    return save_checkpoint(tmp_path / "ckpt", tiny_model, tokenizer, extra={"note": "test"})


def test_round_trip_is_bit_exact(checkpoint, tiny_model, tokenizer):
    model, tok, meta = load_checkpoint(checkpoint)
    for name, tensor in tiny_model.state_dict().items():
        assert torch.equal(tensor, model.state_dict()[name]), name
    assert meta["extra"] == {"note": "test"}
    assert meta["region_features"] == {"kind": "precomputed", "dim": 16, "crop_size": None}
    assert tok.fingerprint() == tokenizer.fingerprint()
    scene = random_scene(6, 16)
    a = Scorer(tiny_model, tokenizer).score(scene, "grab the cup").probs
    b = Scorer.from_checkpoint(checkpoint).score(scene, "grab the cup").probs
    assert np.array_equal(a, b)


def test_weights_get_the_same_permissions_as_the_other_files(checkpoint):
    modes = {p.name: p.stat().st_mode & 0o777 for p in (checkpoint / "model.safetensors",
                                                         checkpoint / "config.json")}
    assert modes["model.safetensors"] == modes["config.json"], modes


def test_new_weights_drop_the_evaluations_of_the_old_ones(checkpoint, tiny_model, tokenizer):
    """A run's best/ is overwritten when a later step wins; what `tdu eval` wrote beside the
    earlier step must not pass for the new one's."""
    for name in ("predictions-validation.jsonl", "top1-test.jsonl"):
        (checkpoint / name).write_text("{}\n")
    (checkpoint / "notes.txt").write_text("mine")
    save_checkpoint(checkpoint, tiny_model, tokenizer)
    assert sorted(p.name for p in checkpoint.iterdir()) == [
        "config.json", "model.safetensors", "notes.txt", "tokenizer"]


def test_missing_folder_and_files(tmp_path, checkpoint):
    with pytest.raises(CheckpointError, match="not a folder"):
        load_checkpoint(tmp_path / "nowhere")
    (checkpoint / "model.safetensors").unlink()
    with pytest.raises(CheckpointError, match="has no model.safetensors"):
        load_checkpoint(checkpoint)
    (checkpoint / "config.json").unlink()
    with pytest.raises(CheckpointError, match="has no config.json"):
        load_checkpoint(checkpoint)


def test_a_run_folder_means_its_best_checkpoint(tmp_path, tiny_model, tokenizer):
    run = tmp_path / "run"
    best = save_checkpoint(run / "best", tiny_model, tokenizer)
    assert resolve_checkpoint(run) == best and resolve_checkpoint(best) == best
    for path in (run, best):
        model, _, _ = load_checkpoint(path)
        assert torch.equal(model.state_dict()["pooler.weight"],
                           tiny_model.state_dict()["pooler.weight"])
        assert Scorer.from_checkpoint(path).checkpoint == best


def test_a_folder_that_is_neither_says_what_was_looked_for(tmp_path):
    (tmp_path / "run" / "latest").mkdir(parents=True)
    with pytest.raises(CheckpointError, match=r"has no config\.json, and is no run folder: it has "
                                              r"no best/config\.json .* backbone/config\.json"):
        load_checkpoint(tmp_path / "run")


def test_truncated_weights(checkpoint):
    path = checkpoint / "model.safetensors"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(checkpoint)


def test_truncated_config(checkpoint):
    path = checkpoint / "config.json"
    path.write_text(path.read_text()[:40])
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_checkpoint(checkpoint)


def test_config_that_does_not_fit_the_code(checkpoint):
    path = checkpoint / "config.json"
    meta = json.loads(path.read_text())
    meta["model"]["attention_heads_per_layer"] = 3
    path.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="attention_heads_per_layer"):
        load_checkpoint(checkpoint)


def test_shape_mismatch_names_the_parameter(checkpoint):
    path = checkpoint / "config.json"
    meta = json.loads(path.read_text())
    meta["model"]["intermediate_size"] = 256
    path.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"layers\.0\.ffn_in\.weight has shape \[128, 64\]"):
        load_checkpoint(checkpoint)


def test_missing_parameter_is_named(checkpoint):
    path = checkpoint / "model.safetensors"
    state = load_file(str(path))
    del state["pooler.weight"]
    save_file(state, str(path))
    with pytest.raises(CheckpointError, match="missing \\['pooler.weight'\\]"):
        load_checkpoint(checkpoint)


def test_other_vocabulary_is_refused(checkpoint):
    path = checkpoint / "config.json"
    meta = json.loads(path.read_text())
    meta["model"]["vocab_size"] = 28996
    path.write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="vocabulary of 28996"):
        load_checkpoint(checkpoint)


def test_other_format_is_refused(checkpoint):
    (checkpoint / "config.json").write_text(json.dumps({"architectures": ["BertModel"]}))
    with pytest.raises(CheckpointError, match="not a tdu checkpoint"):
        load_checkpoint(checkpoint)


def test_half_precision_export_loads_back_close(tmp_path, tokenizer):
    torch.manual_seed(0)
    model = TargetDependentUniter(make_config("tiny")).eval()
    save_checkpoint(tmp_path / "half", model, tokenizer, dtype=torch.float16)
    loaded, _, _ = load_checkpoint(tmp_path / "half")
    assert loaded.pooler.weight.dtype == torch.float32
    torch.testing.assert_close(loaded.pooler.weight, model.pooler.weight, atol=1e-3, rtol=1e-3)
