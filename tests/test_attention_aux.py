"""The attention loss (--attention-aux): the compared objects are the relation's anchors or an
extreme's look-alikes, the loss pulls the supervised head onto their regions, and a run trains
it and resumes exactly."""

import numpy as np
import pytest
import torch

from core_model import make_config
from core_model.data.dataset import DataConfigError, MLUFIDataset
from core_model.data.samples import region_owners
from core_model.training import attention_aux
from core_model.training.attention_aux import (
    AttentionSupervision,
    attention_labels,
    compared_objects,
    held_divergence,
)
from core_model.training.relation_aux import record_scene
from core_model.training.train import train

from .test_relation_aux import (
    MICRO,
    metrics,
    recipe,
    sample,
    small_generated,
    straight_and_resumed,
    two_cups_and_a_can,
)
from .toydata import make_toy_dataset

__all__ = ["small_generated"]   # the module-scoped fixture, shared with the relation tests


def test_the_compared_objects_are_the_anchors_or_the_look_alikes_of_an_extreme():
    scene, position = two_cups_and_a_can(), {k: k for k in range(4)}
    cups = {"colour": "red", "kind": "cup"}
    left_of_can = {"mentions": cups, "relation": {"type": "left_of", "anchors": [2]},
                   "location": None}
    assert compared_objects(sample(left_of_can), scene, position) == [2]
    # the same whichever candidate is scored: the instruction names what to compare with
    assert compared_objects(sample(left_of_can, 0), scene, position) == [2]
    between = {**left_of_can, "relation": {"type": "between", "anchors": [0, 2]}}
    assert compared_objects(sample(between), scene, position) == [0, 2]
    # an anchor the record lost is left out
    assert compared_objects(sample(between), scene, {0: 0, 1: 1, 3: 3}) == [0]
    leftmost = {"mentions": cups, "relation": {"type": "leftmost"},
                "location": {"type": "place", "value": "tl"}}
    assert compared_objects(sample(leftmost), scene, position) == [0, 1]
    # the lower right bin holds one red cup: nothing to rank it among
    lone = {**leftmost, "location": {"type": "place", "value": "br"}}
    assert compared_objects(sample(lone), scene, position) == []
    assert compared_objects(sample({"mentions": cups, "relation": None}), scene, position) == []
    assert compared_objects(sample({**left_of_can, "absent": True}, 0), scene, position) == []


def test_the_loss_counts_supervised_rows_and_pulls_the_head_onto_the_compared_regions():
    loss = AttentionSupervision()
    scores = torch.zeros(3, 2, 5, requires_grad=True)
    labels = torch.tensor([[1, 0, 1, 0, 0, 0, 0],   # slot 1 is the anchor; two padding slots
                           [0, 1, 0, 0, 0, 0, 0],   # not supervised
                           [1, 0, 0, 1, 1, 0, 0]], dtype=torch.int8)
    value = loss.loss(scores.softmax(-1), labels)
    assert value.item() == pytest.approx(-(np.log(1 / 5) + np.log(2 / 5)) / 2)
    value.backward()
    grad = scores.grad
    assert grad[1].abs().sum() == 0                       # the unsupervised row
    assert grad[:, 1 - attention_aux.SUPERVISED_HEAD].abs().sum() == 0   # the other head is free
    assert grad[0, attention_aux.SUPERVISED_HEAD, 1] < 0 < grad[0, attention_aux.SUPERVISED_HEAD, 0]   # descent raises it
    assert (grad[2, attention_aux.SUPERVISED_HEAD, 2:4] < 0).all()
    assert loss.loss(scores.softmax(-1), torch.zeros(3, 7, dtype=torch.int8)).item() == 0.0


def test_the_hold_pulls_only_unsupervised_rows_of_the_head_back_to_the_reference():
    reference = torch.tensor([[0.5, 0.2, 0.1, 0.0, 0.0],
                              [0.1, 0.1, 0.1, 0.1, 0.0]])
    assert held_divergence(reference, reference).item() == pytest.approx(0.0, abs=1e-7)
    # the words' share of the row counts: the same regions at half the mass differ
    assert held_divergence(reference, reference / 2).item() > 0.05
    hold = AttentionSupervision(hold=2.0, reference=torch.nn.Linear(1, 1))
    scores = torch.zeros(2, 2, 5, requires_grad=True)
    labels = torch.tensor([[1, 0, 1, 0, 0, 0],    # supervised: slot 1 is the anchor
                           [0, 0, 0, 0, 0, 0]], dtype=torch.int8)
    held = torch.stack([reference[0], reference[0]])
    value = hold.loss(scores.softmax(-1), labels, held)
    pulled = -np.log(1 / 5)
    assert value.item() == pytest.approx(
        pulled + 2.0 * held_divergence(held[1:], torch.full((1, 5), 0.2)).item(), rel=1e-5)
    value.backward()
    head = attention_aux.SUPERVISED_HEAD
    assert scores.grad[:, 1 - head].abs().sum() == 0
    # row 1 is drawn towards the reference's slot 0 and away from its empty slots
    assert scores.grad[1, head, 0] < 0 < scores.grad[1, head, 4]
    # row 0 feels only the pull onto its anchor, as without the hold
    alone = torch.zeros(2, 2, 5, requires_grad=True)
    AttentionSupervision().loss(alone.softmax(-1), labels).backward()
    assert torch.allclose(scores.grad[0], alone.grad[0])
    with pytest.raises(ValueError, match="needs the model it started from"):
        AttentionSupervision(hold=1.0)


def test_labels_mark_the_context_slots_on_the_compared_objects(small_generated, tokenizer):
    cfg = make_config("demo", **MICRO)
    data = MLUFIDataset(small_generated, "train", cfg, tokenizer, size=None,
                        progress=False)
    labels = attention_labels(data)
    supervised = np.flatnonzero(labels[:, 0])
    assert 0 < len(supervised) < len(data)
    for i in supervised:
        s = data.samples[i]
        record = data.records[s.image_file]
        compared = compared_objects(s, record_scene(record), data.object_positions(s.image_file))
        owners = region_owners(record, data.regions[s.image_file].boxes)
        on = np.flatnonzero(labels[i, 1:])
        assert len(on) and set(owners[data.context_slots[s.image_file][on]]) <= set(compared)


def test_a_run_trains_the_attention_loss_and_resumes_exactly(small_generated, tmp_path):
    straight, again = straight_and_resumed(small_generated, tmp_path,
                                           recipe(relation_aux=1.0, attention_aux=0.5))
    logged = [m for m in straight if "loss" in m]
    assert all(m["attention_loss"] > 0 for m in logged)
    assert straight == again


def test_a_held_run_differs_from_a_free_one_resumes_exactly_and_saves_no_reference(
        small_generated, tmp_path):
    start = tmp_path / "start"
    train(small_generated, start, make_config("demo", **MICRO, dropout=0.1),
          recipe(steps=3, eval_every=3), progress=False)
    held = recipe(relation_aux=1.0, attention_aux=0.5, attention_hold=5.0,
                  init=str(start / "latest"))
    straight, again = straight_and_resumed(small_generated, tmp_path, held)
    assert straight == again
    train(small_generated, tmp_path / "free", make_config("demo", **MICRO, dropout=0.1),
          recipe(relation_aux=1.0, attention_aux=0.5, init=str(start / "latest")),
          progress=False)
    def attention_losses(run):
        return [m["attention_loss"] for m in run if "loss" in m]
    assert attention_losses(straight) != attention_losses(metrics(tmp_path / "free"))
    state = torch.load(tmp_path / "straight" / "latest" / "trainer_state.pt",
                       weights_only=False)
    assert state["attention_heads"] == {}


def test_a_hold_needs_the_attention_loss_and_an_init(small_generated, tmp_path):
    for cfg in (recipe(attention_hold=1.0, init=str(tmp_path)),
                recipe(attention_hold=1.0, attention_aux=0.5)):
        with pytest.raises(ValueError, match="--attention-hold holds"):
            train(small_generated, tmp_path / "run", make_config("demo", **MICRO), cfg,
                  progress=False)
    assert not (tmp_path / "run").exists()


def test_the_attention_loss_needs_data_that_records_relations(tmp_path):
    toy = make_toy_dataset(tmp_path / "toy", places=True)
    with pytest.raises(DataConfigError, match="--attention-aux needs data"):
        train(toy, tmp_path / "run", make_config("demo", **MICRO),
              recipe(attention_aux=1.0), progress=False)
    assert not (tmp_path / "run" / "metrics.jsonl").exists()


def test_with_a_pointer_the_loss_reads_the_pointer_and_pulls_it_onto_the_compared_regions():
    """A model with a pointer is supervised on it, not on a head of its last layer, and a few
    steps on the loss alone move the pointer's mass onto the labelled slot."""
    from core_model.model.model import TargetDependentUniter
    from core_model.training.aux import AuxLoss
    from core_model.training.step import aux_value

    from .test_model import make_batch
    torch.manual_seed(0)
    model = TargetDependentUniter(make_config("tiny", pointer=4, head_source="target"))
    batch = make_batch(model)
    labels = torch.zeros(3, 1 + batch.context_index.shape[1], dtype=torch.int8)
    labels[:, 0], labels[:, 2] = 1, 1            # every row: the compared object is at slot 1
    supervision = AuxLoss("attention", AttentionSupervision(), np.zeros((0, 0)), 1.0)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    masses = []
    for _ in range(30):
        out = model(batch, output_hidden=True)
        value = aux_value(supervision, out, batch, labels)
        assert value.item() == pytest.approx(
            -torch.log(out.pointer[:, 1]).mean().item(), rel=1e-5)
        masses.append(out.pointer[:, 1].mean().item())
        optimizer.zero_grad()
        value.backward()
        optimizer.step()
    assert masses[0] < 0.4 and masses[-1] > 0.9


def test_a_run_trains_the_pointer_and_refuses_to_hold_it(small_generated, tmp_path):
    from core_model.model.checkpoint import load_checkpoint
    config = make_config("demo", **MICRO, pointer=4, dropout=0.1)
    train(small_generated, tmp_path / "run", config,
          recipe(relation_aux=1.0, attention_aux=0.5), progress=False)
    assert all(m["attention_loss"] > 0 for m in metrics(tmp_path / "run") if "loss" in m)
    model, _, _ = load_checkpoint(tmp_path / "run" / "latest")
    assert model.config.pointer == 4 and model.pointer.out.weight.abs().sum() > 0
    with pytest.raises(ValueError, match="no head to hold"):
        train(small_generated, tmp_path / "held", config,
              recipe(attention_aux=0.5, attention_hold=1.0, init=str(tmp_path / "run" / "latest")),
              progress=False)
    assert not (tmp_path / "held").exists()
