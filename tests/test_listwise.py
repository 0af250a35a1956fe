"""Listwise training: the loss, its groups of look-alikes, and a run that trains on them."""

import numpy as np
import pytest
import torch

from core_model import make_config
from core_model.data.dataset import MLUFIDataset, training_order
from core_model.data.pfnpic import ImageRecord, ObjectRecord
from core_model.data.samples import image_groups
from core_model.training.listwise import balanced_pair_loss, listwise_loss
from core_model.training.train import train
from core_model.training.train_config import TrainConfig

from .toydata import make_toy_dataset


def logits_of(s: list[float]) -> torch.Tensor:
    """[B, 2] logits whose log-odds are s."""
    s = torch.tensor(s)
    return torch.stack([torch.zeros_like(s), s], 1).requires_grad_(True)


def test_listwise_loss_is_the_softmax_with_a_null_option_and_favours_the_target():
    logits = logits_of([0.5, 2.0, -1.0, 1.0, 3.0])
    groups = torch.tensor([0, 0, 0, 1, 1])
    labels = torch.tensor([1, 0, 0, 0, 0])        # group 1: nothing meant (an absent object)
    loss = listwise_loss(logits, groups, labels)
    s = logits[:, 1].detach()
    first = torch.logsumexp(torch.cat([torch.zeros(1), s[:3]]), 0) - s[0]
    second = torch.logsumexp(torch.cat([torch.zeros(1), s[3:]]), 0)
    assert torch.allclose(loss, (first + second) / 2)
    loss.backward()
    grad = logits.grad[:, 1]
    assert grad[0] < 0                      # raising the target's s lowers the loss
    assert (grad[1:] > 0).all()             # raising any other's raises it
    # large s does not overflow: the log-sum-exp is shifted
    big = listwise_loss(logits_of([80.0, 90.0]), torch.tensor([0, 0]), torch.tensor([1, 0]))
    assert torch.isfinite(big) and abs(big.item() - 10.0) < 1e-3


def test_balanced_pair_loss_weighs_the_classes_equally():
    logits = logits_of([2.0, -1.0, -1.0, -1.0])
    labels = torch.tensor([1, 0, 0, 0])
    each = torch.nn.functional.cross_entropy(logits, labels, reduction="none")
    assert torch.allclose(balanced_pair_loss(logits, labels), (each[0] + each[1:].mean()) / 2)


def lookalike_record() -> tuple[ImageRecord, np.ndarray]:
    boxes = [[0, 0, 40, 40], [100, 0, 140, 40], [0, 100, 40, 140], [100, 100, 140, 140],
             [150, 150, 190, 190]]
    looks = [("cup", "red"), ("cup", "red"), ("cup", "blue"), ("ball", "red"), ("book", "red")]
    objects = []
    for i, (box, (kind, colour)) in enumerate(zip(boxes, looks, strict=True)):
        objects.append(ObjectRecord(
            box_xyxy=np.array(box, np.float32), dest_box="tl", index=i,
            instructions=["grab the red cup on the left"],
            extra={"kind": kind, "attributes": {"colour": colour},
                   "instruction_info": [{"mentions": {"colour": colour, "kind": kind}}]}))
    record = ImageRecord(image_path=None, image_file="g.png", width=200, height=200,
                         objects=objects, source="test")
    clutter = [[60, 60, 80, 80], [160, 20, 190, 50], [60, 160, 90, 190]]
    return record, np.array(boxes + clutter, np.float32)


def test_a_group_is_the_target_and_negatives_with_the_look_alikes_first():
    record, regions = lookalike_record()
    samples = image_groups(record, regions, seed=0, size=6)
    groups: dict[tuple, list] = {}
    for s in samples:
        groups.setdefault(s.pair, []).append(s)
    assert len(groups) == 5 and all(len(g) == 6 for g in groups.values())
    first = groups[("g.png", 0, 0)]
    assert [s.label for s in first] == [1, 0, 0, 0, 0, 0] and first[0].cand_idx == 0
    assert {s.cand_idx for s in first[1:3]} == {1, 2}    # the twin and the other cup first
    assert image_groups(record, regions, seed=0, size=6) == samples
    # a scene with fewer negatives than a group wants repeats some
    assert len(image_groups(record, regions[:3], seed=0, size=6)) == 3 * 6


def test_absent_groups_name_a_missing_kind_and_hold_no_positive():
    record, regions = lookalike_record()
    samples = image_groups(record, regions, seed=0, size=4, absent=1.0)
    absent = [s for s in samples if s.info.get("absent")]
    assert absent and all(s.label == 0 for s in absent)
    for s in absent:
        assert "cup" not in s.instruction and s.instruction.startswith("grab the red ")


def test_absent_groups_can_take_the_instructions_own_regions_all_negative():
    record, regions = lookalike_record()
    samples = image_groups(record, regions, seed=0, size=4, absent=1.0, absent_regions="group")
    own: dict[tuple, list[int]] = {}
    for s in samples:
        own.setdefault((s.object_index, s.instruction_index), []).append(s.cand_idx)
    for (obj, k), regions_of in own.items():
        if k < 0:    # the absent group of instruction -1 - k: its own group's regions
            assert regions_of == own[(obj, -1 - k)]
            assert obj in regions_of     # region i lies on object i: the target, now negative
    assert any(k < 0 for _, k in own)
    with pytest.raises(ValueError, match="absent_regions"):
        image_groups(record, regions, absent=1.0, absent_regions="nearby")


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy"))


MICRO = dict(hidden_size=32, num_heads=2, intermediate_size=64, word_embedding_dim=16,
             feature_dim=32, crop_size=16, cnn_channels=[8, 16], max_text_len=16,
             max_positions=32)


def test_batches_hold_whole_groups_and_collate_numbers_them(toy, tokenizer):
    config = make_config("demo", **MICRO)
    ds = MLUFIDataset(toy, "train", config, tokenizer, size=None, progress=False, groups=4)
    batches = training_order(ds, 8, epoch=0, seed=0)
    for batch in batches:
        pairs = [ds.samples[i].pair for i in batch]
        assert pairs[0:4] == [pairs[0]] * 4 and pairs[4:8] == [pairs[4]] * 4
        collated = ds.collate(batch)
        assert collated.groups.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
        assert collated.labels.tolist().count(1) == 2
    with pytest.raises(ValueError, match="multiple of the group size"):
        training_order(ds, 6, epoch=0, seed=0)


def test_listwise_training_runs_and_refuses_pair_only_switches(toy, tmp_path):
    cfg = dict(steps=6, batch_size=8, lr=2e-3, eval_every=3, log_every=3, precision="fp32",
               sizes={"train": None, "validation": None, "test": None}, listwise=1.0,
               group_size=4, instruction_noise=0.5)
    summary = train(toy, tmp_path / "run", make_config("demo", **MICRO), TrainConfig(**cfg),
                    progress=False)
    assert summary["sizes"]["train"] % 4 == 0 and summary["steps"] == 6
    with pytest.raises(ValueError, match="choose a pair's negative"):
        train(toy, tmp_path / "bad", make_config("demo", **MICRO),
              TrainConfig(**{**cfg, "hard_negatives": 0.5}), progress=False)
    with pytest.raises(ValueError, match="add --listwise"):
        train(toy, tmp_path / "bad2", make_config("demo", **MICRO),
              TrainConfig(**{**cfg, "listwise": 0.0}), progress=False)
