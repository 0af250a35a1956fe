"""Pretraining: IPOT's plan, the masking rates, and every task's loss on a tiny corpus."""

import json

import numpy as np
import pytest
import torch

from core_model import make_config
from core_model.data.boxes import iou_matrix
from core_model.training.ipot import cosine_cost, ipot, ot_distance
from core_model.training.pretrain import (
    PretrainConfig,
    PretrainCorpus,
    augment_crops,
    detector_accuracy,
    itm_negative,
    mask_regions,
    mask_tokens,
    pretrain,
)
from core_model.training.start import initial_model
from core_model.training.train_config import TrainConfig

from .test_train import MICRO
from .toydata import make_toy_dataset


def test_ipot_plan_has_uniform_marginals_on_valid_entries():
    g = torch.Generator().manual_seed(0)
    text, regions = torch.randn(3, 7, 16, generator=g), torch.randn(3, 5, 16, generator=g)
    text_mask = torch.tensor([[1] * 7, [1] * 4 + [0] * 3, [1] * 6 + [0]], dtype=torch.bool)
    region_mask = torch.tensor([[1] * 5, [1] * 3 + [0] * 2, [1] * 4 + [0]], dtype=torch.bool)
    plan = ipot(cosine_cost(text, regions), text_mask, region_mask)
    for b in range(3):
        m, n = int(text_mask[b].sum()), int(region_mask[b].sum())
        torch.testing.assert_close(plan[b].sum(1)[:m], torch.full((m,), 1 / m), atol=1e-3, rtol=0)
        torch.testing.assert_close(plan[b].sum(0)[:n], torch.full((n,), 1 / n), atol=1e-4, rtol=0)
        assert (plan[b, m:] == 0).all() and (plan[b, :, n:] == 0).all()
        assert plan[b].sum() == pytest.approx(1.0, abs=1e-3)


def test_ot_distance_is_non_negative_and_smaller_for_matched_pairs():
    g = torch.Generator().manual_seed(1)
    regions = torch.randn(8, 6, 32, generator=g)
    matched = regions[:, torch.tensor([0, 1, 2, 3, 4, 5, 0, 2])] + 0.1 * torch.randn(8, 8, 32,
                                                                                   generator=g)
    shuffled = matched[torch.roll(torch.arange(8), 1)]
    tm, rm = torch.ones(8, 8, dtype=torch.bool), torch.ones(8, 6, dtype=torch.bool)
    d_matched = ot_distance(matched, regions, tm, rm)
    d_shuffled = ot_distance(shuffled, regions, tm, rm)
    assert (d_matched >= 0).all() and (d_shuffled >= 0).all()
    assert (d_matched < d_shuffled).all()


def test_ot_distance_gradient_flows_through_the_cost_only():
    text = torch.randn(2, 4, 8, requires_grad=True)
    regions = torch.randn(2, 3, 8)
    ot_distance(text, regions, torch.ones(2, 4, dtype=torch.bool),
                torch.ones(2, 3, dtype=torch.bool)).sum().backward()
    assert text.grad is not None and torch.isfinite(text.grad).all()


def test_mlm_masking_rates():
    g = torch.Generator().manual_seed(0)
    ids = torch.randint(2000, 3000, (400, 30), generator=g)
    ids[:, 0], ids[:, -1] = 101, 102
    mask = torch.ones_like(ids, dtype=torch.bool)
    out, labels = mask_tokens(ids, mask, 0.15, range(999, 30522), 103, g)
    chosen = labels >= 0
    assert not chosen[:, 0].any() and not chosen[:, -1].any()
    assert chosen.float().sum() / (400 * 28) == pytest.approx(0.15, abs=0.01)
    assert (out[chosen] == 103).float().mean() == pytest.approx(0.8, abs=0.03)
    assert (out[chosen] == ids[chosen]).float().mean() == pytest.approx(0.1, abs=0.03)
    assert torch.equal(out[~chosen], ids[~chosen])
    short = torch.tensor([[101, 2000, 102, 0]])
    _, short_labels = mask_tokens(short, short > 0, 0.0, range(999, 30522), 103, g)
    assert short_labels.tolist() == [[-1, 2000, -1, -1]]  # at least one piece, never padding


def test_region_masking_rate_and_at_least_one():
    g = torch.Generator().manual_seed(0)
    mask = torch.ones(500, 20, dtype=torch.bool)
    mask[:, 15:] = False
    chosen = mask_regions(mask, 0.15, g)
    assert not chosen[:, 15:].any() and chosen.any(1).all()
    assert chosen.float().sum() / mask.sum() == pytest.approx(0.15, abs=0.02)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("corpus"), images=(16, 2, 2), seed=5)


@pytest.mark.parametrize("task", ["itm", "mlm", "mrfr", "mrc", "rac"])
def test_each_pretraining_loss_is_finite_and_falls(corpus, tmp_path, task):
    cfg = PretrainConfig(steps=60, batch_size=16, lr=2e-3, warmup=0.1, log_every=10,
                         mix={task: 1}, precision="fp32", save_every=60)
    pretrain([corpus], tmp_path / "run", make_config("demo", **MICRO), cfg, progress=False)
    losses = [json.loads(line)[f"loss_{task}"]
              for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert all(np.isfinite(losses))
    assert np.mean(losses[-2:]) < losses[0], losses


def test_itm_negatives_never_pair_a_description_with_its_own_scene(corpus, tokenizer):
    pairs = PretrainCorpus([corpus], make_config("demo", **MICRO), tokenizer, progress=False)
    rng = np.random.default_rng(0)
    descriptions = [p for p in pairs.pairs if not p.referred]
    instructions = [p for p in pairs.pairs if p.referred]
    assert descriptions and instructions
    always_same_image = PretrainConfig(itm_hard_negatives=1.0)
    for p in descriptions:
        assert itm_negative(pairs, p, always_same_image, rng)[0] != p.image
    on_objects = PretrainConfig(itm_hard_negatives=1.0, itm_object_negatives=True)
    same_image = 0
    for p in instructions:
        for cfg in (always_same_image, on_objects):
            image, region = itm_negative(pairs, p, cfg, rng)
            if image != p.image:
                continue
            same_image += 1
            boxes = pairs.images[image].boxes
            assert iou_matrix(boxes[[region]], boxes[[p.target]])[0, 0] < 0.3
            if cfg.itm_object_negatives:
                assert pairs.soft_labels[image][region, 1:].max() >= 0.5
    assert same_image > len(instructions)


def test_crop_augmentation_without_jitter_only_mirrors():
    crops = torch.randint(0, 256, (64, 3, 16, 16), dtype=torch.uint8)
    out = augment_crops(crops, torch.Generator().manual_seed(0), shift=0, scale=0, brightness=0)
    same = ((out - crops.float()).abs() < 1e-3).flatten(1).all(1)
    mirrored = ((out - crops.float().flip(-1)).abs() < 1e-3).flatten(1).all(1)
    assert bool((same | mirrored).all())
    assert 10 < int(mirrored.sum()) < 54      # about half are flipped


def test_crop_augmentation_jitters_each_crop_within_range_and_repeats_for_a_seed():
    crops = torch.randint(0, 256, (32, 3, 16, 16), dtype=torch.uint8)
    first = augment_crops(crops, torch.Generator().manual_seed(3))
    again = augment_crops(crops, torch.Generator().manual_seed(3))
    other = augment_crops(crops, torch.Generator().manual_seed(4))
    assert first.shape == crops.shape and first.min() >= 0 and first.max() <= 255
    assert torch.equal(first, again) and not torch.equal(first, other)
    plain = crops.float()
    assert bool(((first - plain).abs().flatten(1).amax(1) > 0).all())
    # brightness moves the mean by at most 10 % (plus what the shift resamples)
    assert bool(((first.mean((1, 2, 3)) / plain.mean((1, 2, 3)) - 1).abs() < 0.25).all())


def test_augmented_region_classification_trains(corpus, tmp_path):
    cfg = PretrainConfig(steps=30, batch_size=16, lr=2e-3, log_every=10, mix={"rac": 1},
                         precision="fp32", save_every=30, augment=True)
    pretrain([corpus], tmp_path / "run", make_config("demo", **MICRO), cfg, progress=False)
    losses = [json.loads(line)["loss_rac"]
              for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert all(np.isfinite(losses)) and losses[-1] < losses[0], losses
    saved = json.loads((tmp_path / "run" / "pretrain_config.json").read_text())
    assert saved["pretrain"]["augment"] is True


def test_fine_tuning_starts_from_the_pretrained_backbone(corpus, tmp_path):
    cfg = PretrainConfig(steps=4, batch_size=8, precision="fp32", log_every=2, save_every=4)
    pretrain([corpus], tmp_path / "pre", make_config("demo", **MICRO), cfg, progress=False)
    from core_model.model.checkpoint import load_checkpoint
    backbone, _, _ = load_checkpoint(tmp_path / "pre" / "backbone")
    from core_model.model.tokenizer import InstructionTokenizer
    model = initial_model(make_config("demo", **MICRO), TrainConfig(init=str(tmp_path / "pre")),
                          InstructionTokenizer())
    assert torch.equal(model.classifier.weight, backbone.classifier.weight)  # the ITM head
    with pytest.raises(FileExistsError, match="--resume"):
        pretrain([corpus], tmp_path / "pre", make_config("demo", **MICRO), cfg, progress=False)


def test_pretraining_resumes_exactly_after_a_kill(corpus, tmp_path):
    """Killed after logging past its last checkpoint: the resumed run's log and weights match
    an uninterrupted run's."""
    config = make_config("demo", **MICRO)
    cfg = PretrainConfig(steps=6, batch_size=8, precision="fp32", log_every=1, save_every=3)
    pretrain([corpus], tmp_path / "straight", config, cfg, progress=False)
    pretrain([corpus], tmp_path / "resumed", config, cfg, progress=False, stop_at=3)
    with open(tmp_path / "resumed" / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": 4, "loss_itm": 9.9}) + "\n")
    pretrain([corpus], tmp_path / "resumed", config, cfg, resume=True, progress=False)
    def logged(run):
        return [{k: v for k, v in json.loads(line).items() if k != "samples_per_s"}
                for line in (tmp_path / run / "metrics.jsonl").open()]
    assert logged("resumed") == logged("straight")
    a, b = (torch.load(tmp_path / run / "latest.pt", weights_only=False)["model"]
            for run in ("straight", "resumed"))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_pretraining_on_a_fixed_detector_keeps_its_cnn(corpus, tmp_path):
    """The paper's order: a detector first (RAC trains the CNN), then the transformer is
    pretrained on its fixed features, and fine-tuning can swap in another run's CNN."""
    from core_model.model.checkpoint import load_checkpoint
    from core_model.model.tokenizer import InstructionTokenizer
    config = make_config("demo", **MICRO)
    def rac_losses(out, steps, **kw):
        pretrain([corpus], out, config, PretrainConfig(
            steps=steps, batch_size=8, lr=1e-2, precision="fp32", mix={"rac": 1}, log_every=1,
            save_every=steps, **kw), progress=False)
        return [json.loads(line)["loss_rac"] for line in (out / "metrics.jsonl").open()]

    rac_losses(tmp_path / "untrained", 1)
    fresh_losses = rac_losses(tmp_path / "detector", 12)
    detector, _, _ = load_checkpoint(tmp_path / "detector" / "backbone")
    # continuing it on another corpus keeps its kind/colour heads, not just the CNN
    continued = rac_losses(tmp_path / "domain-detector", 1, init=str(tmp_path / "detector"))
    assert continued[0] < 0.8 * fresh_losses[0], (continued, fresh_losses)
    seen = detector_accuracy(tmp_path / "detector", corpus, split="train")
    assert seen["regions"] > 0 and np.isnan(seen["colour"])  # the toy objects have no colour
    assert seen["kind"] > detector_accuracy(tmp_path / "untrained", corpus, split="train")["kind"]
    pretrain([corpus], tmp_path / "pre", config,
             PretrainConfig(steps=6, batch_size=8, precision="fp32", mix={"itm": 1, "mlm": 1},
                            init=str(tmp_path / "detector"), freeze_region_encoder=True,
                            save_every=6), progress=False)
    pre, _, _ = load_checkpoint(tmp_path / "pre" / "backbone")
    for a, b in zip(detector.region_encoder.parameters(), pre.region_encoder.parameters(),
                    strict=True):
        assert torch.equal(a, b)
    assert not torch.equal(detector.classifier.weight, pre.classifier.weight)
    # a deeper transformer cannot start from the detector whole, only from its CNN
    deeper = make_config("demo", **{**MICRO, "num_layers": config.num_layers + 1})
    with pytest.raises(Exception, match="num_layers is 2 there, 3 here"):
        pretrain([corpus], tmp_path / "deep-whole", deeper,
                 PretrainConfig(steps=2, init=str(tmp_path / "detector")), progress=False)
    pretrain([corpus], tmp_path / "deep", deeper,
             PretrainConfig(steps=2, batch_size=8, precision="fp32", mix={"itm": 1},
                            region_encoder_init=str(tmp_path / "detector"),
                            freeze_region_encoder=True, save_every=2), progress=False)
    deep, _, _ = load_checkpoint(tmp_path / "deep" / "backbone")
    assert len(deep.layers) == config.num_layers + 1
    assert torch.equal(deep.region_encoder.out.weight, detector.region_encoder.out.weight)
    with pytest.raises(ValueError, match="rac"):
        pretrain([corpus], tmp_path / "bad", config,
                 PretrainConfig(steps=2, mix={"rac": 1}, freeze_region_encoder=True),
                 progress=False)

    fresh = initial_model(config, TrainConfig(init=str(tmp_path / "pre"), seed=3,
                                              region_encoder_init=str(tmp_path / "detector")),
                          InstructionTokenizer())
    assert torch.equal(fresh.region_encoder.out.weight, detector.region_encoder.out.weight)
    assert torch.equal(fresh.classifier.weight, pre.classifier.weight)
    with pytest.raises(Exception, match="region encoder .* does not fit.*cnn_channels"):
        initial_model(make_config("demo", **{**MICRO, "cnn_channels": [8, 8]}),
                      TrainConfig(region_encoder_init=str(tmp_path / "detector")),
                      InstructionTokenizer())
