"""Training: the loss falls, resume is exact, evaluation counts right, bad inputs stop early."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from core_model import Scorer, make_config
from core_model.data.dataset import DataConfigError, MLUFIDataset, training_order
from core_model.data.samples import Sample
from core_model.model.checkpoint import CheckpointError, load_checkpoint
from core_model.scoring.evaluate import accuracy_by_candidate, accuracy_by_kind, confusion
from core_model.training.optimizer import learning_rate
from core_model.training.train import train
from core_model.training.train_config import TrainConfig

from .toydata import make_toy_dataset

MICRO = dict(hidden_size=32, num_heads=2, intermediate_size=64, word_embedding_dim=16,
             feature_dim=32, crop_size=16, cnn_channels=[8, 16], max_text_len=16,
             max_positions=32)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy"))


def micro_config(**overrides):
    return make_config("demo", **{**MICRO, **overrides})


def recipe(**overrides) -> TrainConfig:
    base = dict(steps=8, batch_size=8, lr=2e-3, eval_every=4, log_every=2, warmup=0.25,
                precision="fp32", sizes={"train": None, "validation": None, "test": None})
    return TrainConfig(**{**base, **overrides})


def read_metrics(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_short_training_lowers_the_loss(toy, tmp_path):
    summary = train(toy, tmp_path / "run", micro_config(head_source="target"),
                    recipe(steps=200, batch_size=16, eval_every=100, log_every=20, warmup=0.1),
                    progress=False)
    losses = [m["loss"] for m in read_metrics(tmp_path / "run") if "loss" in m and "split" not in m]
    assert np.mean(losses[-3:]) < 0.85 * losses[0], losses
    assert summary["best_step"] in (100, 200)
    assert (tmp_path / "run" / "best" / "model.safetensors").is_file()
    assert 0.0 <= summary["test_accuracy"] <= 1.0
    # each checkpoint knows its training words, so the scorer mends typos to them
    from core_model.data.spelling import LEXICON_FILE
    words = json.loads((tmp_path / "run" / "best" / LEXICON_FILE).read_text())["words"]
    assert words and all(n >= 20 for n in words.values())
    assert Scorer.from_checkpoint(tmp_path / "run").spelling.words == words


def test_resume_continues_exactly(toy, tmp_path):
    cfg = micro_config(dropout=0.1)
    train(toy, tmp_path / "straight", cfg, recipe(), progress=False)
    train(toy, tmp_path / "resumed", cfg, recipe(), progress=False, stop_at=3)
    with open(tmp_path / "resumed" / "metrics.jsonl", "a") as f:  # killed after logging step 4
        f.write(json.dumps({"step": 4, "loss": 9.9}) + "\n")
    train(toy, tmp_path / "resumed", cfg, recipe(), resume=True, progress=False)
    strip = [{k: v for k, v in m.items() if k != "samples_per_s"} for m in
             read_metrics(tmp_path / "straight")]
    again = [{k: v for k, v in m.items() if k != "samples_per_s"} for m in
             read_metrics(tmp_path / "resumed")]
    assert strip == again
    a, _, _ = load_checkpoint(tmp_path / "straight" / "latest")
    b, _, _ = load_checkpoint(tmp_path / "resumed" / "latest")
    for name, tensor in a.state_dict().items():
        assert torch.equal(tensor, b.state_dict()[name]), name


def test_top1_selection_keeps_the_step_whose_best_box_is_right_most_often(toy, tmp_path):
    summary = train(toy, tmp_path / "run", micro_config(), recipe(select="top1"),
                    progress=False)
    validation = [m for m in read_metrics(tmp_path / "run") if m.get("split") == "validation"]
    assert [m["step"] for m in validation] == [4, 8]
    top1 = [m["top1"] for m in validation]
    assert all(0.0 <= v <= 1.0 for v in top1)
    best = validation[int(np.argmax(top1))]        # the first of equal figures stays
    assert summary["selected_by"] == "top1" and summary["best_step"] == best["step"]
    assert summary["validation_top1"] == best["top1"]
    assert summary["validation_accuracy"] == best["accuracy"]
    _, _, meta = load_checkpoint(tmp_path / "run" / "best")
    assert meta["extra"]["step"] == best["step"]


def test_a_resume_may_switch_selection_and_then_judges_its_step_again(toy, tmp_path):
    cfg = micro_config()
    train(toy, tmp_path / "run", cfg, recipe(), progress=False, stop_at=4, command="tdu train")
    summary = train(toy, tmp_path / "run", cfg, recipe(select="top1"), resume=True,
                    progress=False, command="tdu train --resume --select top1")
    validation = [m for m in read_metrics(tmp_path / "run") if m.get("split") == "validation"]
    assert [m["step"] for m in validation] == [4, 4, 8]
    assert "top1" not in validation[0] and "top1" in validation[1]
    assert summary["selected_by"] == "top1"
    assert summary["best_step"] == (8 if validation[2]["top1"] > validation[1]["top1"] else 4)
    config = json.loads((tmp_path / "run" / "train_config.json").read_text())
    assert config["command"] == "tdu train"
    assert config["resumed"] == ["tdu train --resume --select top1"]
    # resumed without --select, the run goes on selecting as it did
    again = train(toy, tmp_path / "run", cfg, recipe(steps=12), resume=True, progress=False)
    assert again["selected_by"] == "top1"
    assert [m["step"] for m in read_metrics(tmp_path / "run")
            if m.get("split") == "validation"] == [4, 4, 8, 12]


def test_an_existing_run_is_not_overwritten(toy, tmp_path):
    train(toy, tmp_path / "run", micro_config(), recipe(steps=4), progress=False)
    with pytest.raises(FileExistsError, match="--resume"):
        train(toy, tmp_path / "run", micro_config(), recipe(steps=4), progress=False)
    with pytest.raises(CheckpointError, match="another model config"):
        train(toy, tmp_path / "run", micro_config(hidden_size=64), recipe(steps=8), resume=True,
              progress=False)


def test_a_truncated_trainer_state_is_a_clear_error(toy, tmp_path):
    """CheckpointError, which the tdu command prints as one line (core_model/cli/__init__.py)."""
    train(toy, tmp_path / "run", micro_config(), recipe(steps=4), progress=False, stop_at=2)
    state = tmp_path / "run" / "latest" / "trainer_state.pt"
    state.write_bytes(state.read_bytes()[:1000])      # killed while the disk filled up
    with pytest.raises(CheckpointError, match="trainer_state.pt cannot be read.*truncated"):
        train(toy, tmp_path / "run", micro_config(), recipe(steps=4), resume=True,
              progress=False)


def test_data_that_does_not_fit_the_config_fails_before_training(toy, tmp_path):
    with pytest.raises(DataConfigError, match="--features"):
        train(toy, tmp_path / "run", make_config("tiny"), recipe(), progress=False)
    assert not (tmp_path / "run" / "metrics.jsonl").exists()


def test_a_corrupt_init_checkpoint_fails_before_training(toy, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        train(toy, tmp_path / "run", micro_config(), recipe(init=str(bad)), progress=False)
    assert not (tmp_path / "run" / "metrics.jsonl").exists()


def test_schedule_warms_up_then_decays_to_zero():
    cfg = TrainConfig(steps=100, lr=1e-3, warmup=0.1)
    assert learning_rate(0, cfg) == pytest.approx(1e-4)
    assert learning_rate(9, cfg) == pytest.approx(1e-3)
    assert learning_rate(55, cfg) == pytest.approx(0.5e-3)
    assert learning_rate(99, cfg) < 2e-5


def test_training_order_is_a_function_of_seed_and_epoch(toy, tokenizer):
    ds = MLUFIDataset(toy, "train", micro_config(), tokenizer, size=None, progress=False)
    a = training_order(ds, 8, epoch=0, seed=1)
    assert a == training_order(ds, 8, epoch=0, seed=1)
    assert a != training_order(ds, 8, epoch=1, seed=1)
    flat = [i for b in a for i in b]
    assert len(flat) == len(set(flat)) and all(len(b) == 8 for b in a)


def padding(ds, batches) -> int:
    """Padded text and context slots over the batches."""
    total = 0
    for b in batches:
        text = [len(ds.token_ids[i]) for i in b]
        regions = [len(ds.context_slots[ds.samples[i].image_file]) for i in b]
        total += len(b) * (max(text) + max(regions)) - sum(text) - sum(regions)
    return total


def test_bucketed_batches_hold_the_same_samples_with_less_padding(toy, tokenizer):
    ds = MLUFIDataset(toy, "train", micro_config(), tokenizer, size=None, progress=False)
    for epoch in (0, 1):
        plain = training_order(ds, 8, epoch=epoch, seed=1)
        bucketed = training_order(ds, 8, epoch=epoch, seed=1, bucket_pool=4)
        assert bucketed == training_order(ds, 8, epoch=epoch, seed=1, bucket_pool=4)
        flat = [i for b in bucketed for i in b]
        assert len(flat) == len(set(flat)) and all(len(b) == 8 for b in bucketed)
        assert sorted(flat) == sorted(i for b in plain for i in b)  # each sample once
        assert len(ds) - len(flat) < 8
        assert padding(ds, bucketed) < padding(ds, plain)


def test_a_run_saved_before_auto_and_bucketing_resumes_as_it_ran(toy, tmp_path):
    """Its trainer state says fp32 and has no bucket_pool: it goes on without bucketing."""
    cfg = micro_config()
    train(toy, tmp_path / "straight", cfg, recipe(bucket_pool=0), progress=False)
    train(toy, tmp_path / "old", cfg, recipe(bucket_pool=0), progress=False, stop_at=3)
    path = tmp_path / "old" / "latest" / "trainer_state.pt"
    state = torch.load(path, weights_only=False)
    state["train_config"].pop("bucket_pool")
    state["train_config"]["precision"] = "fp32"
    torch.save(state, path)
    train(toy, tmp_path / "old", cfg, recipe(), resume=True, progress=False)
    a, _, _ = load_checkpoint(tmp_path / "straight" / "latest")
    b, _, _ = load_checkpoint(tmp_path / "old" / "latest")
    for name, tensor in a.state_dict().items():
        assert torch.equal(tensor, b.state_dict()[name]), name


def test_confusion_matrix_on_known_predictions():
    labels = np.array([1, 1, 1, 0, 0, 0, 0, 1])
    preds = np.array([1, 0, 1, 0, 1, 0, 0, 0])
    assert confusion(labels, preds) == {"accuracy": 5 / 8, "tp": 2, "tn": 3, "fp": 1, "fn": 2,
                                        "n": 8}


def test_accuracy_by_instruction_kind():
    def sample(label, kinds, needs):
        return Sample(id="x", image_file="a.png", object_index=0, instruction_index=0,
                      instruction="i", cand_idx=0, cand_box=[0, 0, 1, 1], gt_box=[0, 0, 1, 1],
                      iou=1.0, label=label, info={"kinds": kinds, "needs_context": needs})
    samples = [sample(1, ["attribute"], False), sample(0, ["attribute", "destination"], False),
               sample(1, ["attribute", "relation"], True), sample(0, ["location"], True)]
    probs = np.array([0.9, 0.8, 0.2, 0.1])
    by_kind = accuracy_by_kind(samples, probs)
    assert by_kind["all"]["accuracy"] == 0.5
    assert by_kind["attribute only"] == {"accuracy": 0.5, "tp": 1, "tn": 0, "fp": 1, "fn": 0,
                                         "n": 2}
    assert by_kind["relation"]["fn"] == 1 and by_kind["location"]["tn"] == 1
    assert by_kind["needs context"]["n"] == 2


def test_accuracy_by_what_the_candidate_is():
    from core_model.data.pfnpic import ImageRecord, ObjectRecord
    boxes = [[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10]]
    objects = [ObjectRecord(np.array(b, np.float32), "tl", ["i"], k, {"kind": kind})
               for k, (b, kind) in enumerate(zip(boxes, ["cup", "cup", "bottle"], strict=True))]
    record = ImageRecord(Path("a.png"), "a.png", 100, 100, objects, "x")

    def sample(label, box):
        return Sample(id="x", image_file="a.png", object_index=0, instruction_index=0,
                      instruction="i", cand_idx=0, cand_box=box, gt_box=boxes[0], iou=0.0,
                      label=label)
    samples = [sample(1, boxes[0]), sample(0, boxes[1]), sample(0, boxes[2]),
               sample(0, [60, 60, 90, 90]), sample(0, [20, 0, 24, 10])]
    probs = np.array([0.9, 0.8, 0.2, 0.1, 0.7])
    groups = accuracy_by_candidate(samples, probs, {"a.png": record})
    assert groups == {"the target": {"n": 1, "accuracy": 1.0},
                      "another object, same kind": {"n": 1, "accuracy": 0.0},
                      "another object, other kind": {"n": 1, "accuracy": 1.0},
                      "background or part": {"n": 2, "accuracy": 0.5}}


def test_tdu_eval_prints_the_report_and_writes_predictions(toy, tmp_path):
    train(toy, tmp_path / "run", micro_config(), recipe(steps=4), progress=False)
    out = subprocess.run([sys.executable, "-m", "core_model.cli", "eval", "--checkpoint",
                          str(tmp_path / "run" / "best"), "--data", str(toy), "--split", "test",
                          "--size", "all", "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    lines = [json.loads(x) for x in open(report["predictions"])]
    m = report["metrics"]
    assert sum(g["n"] for g in report["by_candidate"].values()) == m["n"]
    assert len(lines) == m["n"] and m["tp"] + m["tn"] + m["fp"] + m["fn"] == m["n"]
    first = lines[0]
    assert {"id", "instruction", "cand_box", "target_box", "label", "p", "pred"} <= set(first)
    assert sum(x["pred"] == x["label"] for x in lines) / len(lines) == pytest.approx(m["accuracy"])
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["test_accuracy"] == pytest.approx(m["accuracy"])


def test_eval_writes_predictions_beside_a_run_but_never_into_the_package(tmp_path, monkeypatch):
    from core_model.cli.eval import default_predictions_path
    from core_model.model.paths import BUNDLED_DEMO
    monkeypatch.chdir(tmp_path)
    assert default_predictions_path(tmp_path / "run" / "best", "test") == \
        tmp_path / "run" / "best" / "predictions-test.jsonl"
    assert default_predictions_path(BUNDLED_DEMO, "validation") == \
        tmp_path / "predictions-validation.jsonl"


def test_ddp_two_processes_train_one_model(toy, tmp_path):
    """torchrun with 2 CPU processes (gloo): both ranks hold identical weights, and the loss
    matches a single process on the same global batch."""
    config = tmp_path / "micro.json"
    config.write_text(json.dumps({"preset": "demo", "model": MICRO}))
    common = ["train", "--data", str(toy), "--config", str(config), "--steps", "3",
              "--batch-size", "8", "--precision", "fp32", "--sizes", "all", "--eval-every", "3",
              "--log-every", "1", "--dropout", "0", "--lr", "1e-3", "--no-progress"]
    ddp = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                          "--nproc_per_node=2", "-m", "core_model.cli", *common, "--out",
                          str(tmp_path / "ddp")], capture_output=True, text=True, timeout=600)
    assert ddp.returncode == 0, ddp.stderr[-3000:]
    single = subprocess.run([sys.executable, "-m", "core_model.cli", *common, "--out",
                             str(tmp_path / "single")], capture_output=True, text=True,
                            timeout=600)
    assert single.returncode == 0, single.stderr[-3000:]
    summary = json.loads((tmp_path / "ddp" / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["ranks_max_weight_difference"] == 0.0
    steps = lambda run: [m for m in read_metrics(run) if "split" not in m]  # noqa: E731
    a, b = steps(tmp_path / "ddp"), steps(tmp_path / "single")
    assert [m["step"] for m in a] == [m["step"] for m in b] == [1, 2, 3]
    for x, y in zip(a, b, strict=True):
        assert x["loss"] == pytest.approx(y["loss"], abs=1e-4)
    m1, _, _ = load_checkpoint(tmp_path / "ddp" / "latest")
    m2, _, _ = load_checkpoint(tmp_path / "single" / "latest")
    for name, tensor in m1.state_dict().items():
        torch.testing.assert_close(tensor, m2.state_dict()[name], atol=1e-4, rtol=1e-3)


def test_init_from_a_checkpoint_copies_its_weights(toy, tmp_path):
    train(toy, tmp_path / "first", micro_config(), recipe(steps=4), progress=False)
    source, _, _ = load_checkpoint(tmp_path / "first" / "latest")
    from core_model.model.tokenizer import InstructionTokenizer
    from core_model.training.start import initial_model
    model = initial_model(micro_config(), recipe(init=str(tmp_path / "first" / "latest")),
                          InstructionTokenizer())
    assert torch.equal(model.pooler.weight, source.pooler.weight)
    with pytest.raises(CheckpointError, match="hidden_size is 32 there, 64 here"):
        initial_model(micro_config(hidden_size=64), recipe(init=str(tmp_path / "first" / "latest")),
                      InstructionTokenizer())
    grown = initial_model(micro_config(geometry_bias=True),
                          recipe(init=str(tmp_path / "first" / "latest")), InstructionTokenizer())
    assert torch.equal(grown.pooler.weight, source.pooler.weight)
    assert not grown.geometry_bias.mlp[-1].weight.any()
    gated = initial_model(micro_config(geometry_gates=2),
                          recipe(init=str(tmp_path / "first" / "latest")), InstructionTokenizer())
    assert torch.equal(gated.pooler.weight, source.pooler.weight)
    assert not any(mix.weight.any() for mix in gated.geometry_gates.mix)
    valued = initial_model(micro_config(geometry_values=4),
                           recipe(init=str(tmp_path / "first" / "latest")), InstructionTokenizer())
    assert torch.equal(valued.pooler.weight, source.pooler.weight)
    assert not any(out.weight.any() for out in valued.geometry_values.out)
    with pytest.raises(CheckpointError, match="geometry_bias is True there, False here"):
        grown_run = tmp_path / "grown"
        train(toy, grown_run, micro_config(geometry_bias=True),
              recipe(steps=2, init=str(tmp_path / "first" / "latest")), progress=False)
        initial_model(micro_config(), recipe(init=str(grown_run / "latest")),
                      InstructionTokenizer())


def test_the_geometry_bias_can_learn_faster_than_the_rest():
    """Its own learning-rate multiplier, for a bias grown at zero on a trained model."""
    from core_model.model.architectures import build_model
    from core_model.training.optimizer import make_optimizer
    model = build_model(micro_config(geometry_bias=True, geometry_gates=2, geometry_values=4))
    groups = make_optimizer(model, recipe(geometry_lr_scale=10.0)).param_groups
    geometry = {id(p) for p in [*model.geometry_bias.parameters(),
                                *model.geometry_gates.parameters(),
                                *model.geometry_values.parameters()]}
    for g in groups:
        inside = {id(p) in geometry for p in g["params"]}
        assert len(inside) == 1 and g["lr_scale"] == (10.0 if inside.pop() else 1.0)
    assert sum(len(g["params"]) for g in groups) == sum(1 for _ in model.parameters())


def test_precomputed_npz_features_train_the_paper_layout(toy, tmp_path):
    """A folder of UNITER-layout .npz files (boxes, features) replaces the built-in CNN."""
    from core_model.data.npz_features import write_region_features
    from core_model.data.pfnpic import load_split
    rng = np.random.default_rng(0)
    features = tmp_path / "features"
    for split in ("train", "validation", "test"):
        for record in load_split(toy, split).records:
            boxes = np.concatenate([record.gt_boxes, [[0, 0, 30, 30], [100, 80, 150, 115]]])
            write_region_features(features / (record.image_file.rsplit(".", 1)[0] + ".npz"),
                                  boxes, rng.normal(size=(len(boxes), 16)),
                                  np.linspace(0.9, 0.5, len(boxes)), record.width, record.height)
    summary = train(toy, tmp_path / "run", make_config("tiny"),
                    recipe(steps=4, features_dir=str(features)), progress=False)
    assert summary["steps"] == 4 and summary["sizes"]["train"] > 0
    with pytest.raises(Exception, match="64"):
        train(toy, tmp_path / "wrong", make_config("tiny", feature_dim=64),
              recipe(steps=4, features_dir=str(features)), progress=False)


def test_a_frozen_region_encoder_runs_once_and_changes_nothing(toy, tmp_path):
    """With the CNN frozen, the dataset holds its features instead of crops; the model then
    gives the same logits as when it reads the crops itself."""
    from core_model.model.model import TargetDependentUniter
    from core_model.model.tokenizer import InstructionTokenizer
    config = micro_config()
    torch.manual_seed(0)
    model = TargetDependentUniter(config).eval()
    tokenizer = InstructionTokenizer(max_len=config.max_text_len)
    crops = MLUFIDataset(toy, "validation", config, tokenizer, size=None, progress=False)
    encoded = MLUFIDataset(toy, "validation", config, tokenizer, size=None, progress=False)
    encoded.encode_regions(model.region_encoder)
    indices = list(range(min(8, len(crops))))
    a, b = crops.collate(indices), encoded.collate(indices)
    assert a.regions.dtype == torch.uint8 and b.regions.shape[1] == config.feature_dim
    with torch.no_grad():
        torch.testing.assert_close(model(a).logits, model(b).logits, atol=1e-5, rtol=1e-4)
    run = train(toy, tmp_path / "frozen", config, recipe(freeze_region_encoder=True),
                progress=False)
    assert run["steps"] == 8
    after, _, _ = load_checkpoint(tmp_path / "frozen" / "latest")
    torch.manual_seed(0)
    start = TargetDependentUniter(config).state_dict()
    for name, tensor in after.state_dict().items():
        if name.startswith("region_encoder."):
            assert torch.equal(tensor, start[name]), name


def test_half_context_is_a_fixed_random_half_of_each_images_regions(toy, tokenizer):
    """Ablation (iii): half the regions, not just the most confident half (which on the
    simulated detector would drop only clutter)."""
    full = MLUFIDataset(toy, "train", micro_config(), tokenizer, size=None, progress=False)
    half = MLUFIDataset(toy, "train", micro_config(), tokenizer, size=None, progress=False,
                        context_fraction=0.5)
    prefixes = 0
    for name, r in half.regions.items():
        slots = half.context_slots[name]
        assert len(slots) == max(1, round(len(r.boxes) / 2))
        assert len(set(slots)) == len(slots) and slots.max() < len(r.boxes)
        assert list(full.context_slots[name]) == list(range(len(r.boxes)))
        prefixes += list(slots) == list(range(len(slots)))
    assert prefixes < len(half.regions) / 2
    a, b = half.collate([0, 1, 2]), half.collate([0, 1, 2])
    assert torch.equal(a.context_index, b.context_index)
    assert (a.context_mask.sum(1) == torch.tensor(
        [len(half.context_slots[half.samples[i].image_file]) for i in range(3)])).all()


@pytest.fixture(scope="module")
def toy_places(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy-places"), places=True)


def test_the_place_loss_trains_its_heads_and_resumes_exactly(toy_places, tmp_path):
    cfg = micro_config(dropout=0.1)
    aux = dict(place_aux=1.0, place_swaps=0.5)
    plain = train(toy_places, tmp_path / "plain", cfg, recipe(place_swaps=0.5), progress=False)
    straight = train(toy_places, tmp_path / "straight", cfg, recipe(**aux), progress=False)
    train(toy_places, tmp_path / "resumed", cfg, recipe(**aux), progress=False, stop_at=3)
    train(toy_places, tmp_path / "resumed", cfg, recipe(**aux), resume=True, progress=False)
    logged = [m for m in read_metrics(tmp_path / "straight") if "loss" in m]
    assert all(m["place_loss"] > 0 for m in logged)
    assert "place_loss" not in read_metrics(tmp_path / "plain")[0]
    strip = [{k: v for k, v in m.items() if k != "samples_per_s"} for m in
             read_metrics(tmp_path / "straight")]
    again = [{k: v for k, v in m.items() if k != "samples_per_s"} for m in
             read_metrics(tmp_path / "resumed")]
    assert strip == again         # the heads' weights and optimizer state resume too
    state = torch.load(tmp_path / "straight" / "latest" / "trainer_state.pt", weights_only=False)
    assert state["place_heads"]["named.weight"].shape == (4 + 1, MICRO["hidden_size"])
    # the heads change the model's gradient, and are not part of its checkpoint
    a, _, _ = load_checkpoint(tmp_path / "straight" / "latest")
    b, _, _ = load_checkpoint(tmp_path / "plain" / "latest")
    assert a.state_dict().keys() == b.state_dict().keys()
    assert not torch.equal(a.classifier.weight, b.classifier.weight)
    assert plain["steps"] == straight["steps"]


def test_the_place_loss_needs_data_that_records_places(toy, tmp_path):
    with pytest.raises(DataConfigError, match="--place-aux needs data"):
        train(toy, tmp_path / "run", micro_config(), recipe(place_aux=1.0), progress=False)
    assert not (tmp_path / "run" / "metrics.jsonl").exists()
