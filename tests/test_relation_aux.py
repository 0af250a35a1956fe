"""The relation heads (--relation-aux): labels true to the scene, a loss over known labels only,
and a run that trains them and resumes exactly."""

import json

import numpy as np
import pytest
import torch

from core_model import make_config
from core_model.data.dataset import DataConfigError
from core_model.data.samples import Sample
from core_model.data.synth.dataset import generate
from core_model.data.synth.world import SceneObject, SynthScene
from core_model.training.relation_aux import RELATIONS, RelationHeads, sample_relation_labels
from core_model.training.train import train
from core_model.training.train_config import TrainConfig

from .toydata import make_toy_dataset

MICRO = dict(hidden_size=32, num_heads=2, intermediate_size=64, word_embedding_dim=16,
             feature_dim=32, crop_size=16, cnn_channels=[8, 16], max_text_len=48,
             max_positions=64)


def two_cups_and_a_can() -> SynthScene:
    """Two red cups side by side in the upper left bin, a blue can right of the right one, and a
    red cup alone in the lower right bin."""
    def obj(kind, colour, place, box):
        return SceneObject(kind, colour, "plain", "medium", place, box=box)
    objects = [obj("cup", "red", "tl", (20, 40, 60, 80)), obj("cup", "red", "tl", (120, 40, 160, 80)),
               obj("can", "blue", "tl", (175, 40, 205, 80)),
               obj("cup", "red", "br", (420, 300, 460, 340))]
    return SynthScene("tabletop", np.zeros((480, 640, 0), np.uint8), objects, (), near=22.4)


def sample(info: dict, label: int = 1) -> Sample:
    return Sample(id="s", image_file="0.png", object_index=0, instruction_index=0,
                  instruction="...", cand_idx=0, cand_box=[0, 0, 1, 1], gt_box=[0, 0, 1, 1],
                  iou=1.0, label=label, info=info)


def own(labels: np.ndarray, relation: str) -> int:
    return int(labels[1 + RELATIONS.index(relation)])


def test_extreme_labels_say_which_look_alike_is_furthest_in_its_bin():
    scene, position = two_cups_and_a_can(), {k: k for k in range(4)}
    info = {"mentions": {"colour": "red", "kind": "cup"}, "relation": {"type": "leftmost"},
            "location": {"type": "place", "value": "tl"}}
    left = sample_relation_labels(sample(info), scene, 0, position)
    right = sample_relation_labels(sample(info, 0), scene, 1, position)
    assert left[0] == RELATIONS.index("leftmost")
    assert (own(left, "leftmost"), own(left, "rightmost")) == (1, 0)
    assert (own(right, "leftmost"), own(right, "rightmost")) == (0, 1)
    # the cups lie level: which is topmost is too close to call
    assert own(left, "topmost") == own(right, "topmost") == -1
    # the can is no look-alike, the lone cup of the lower right bin has none: nothing to rank
    for candidate in (2, 3):
        labels = sample_relation_labels(sample(info, 0), scene, candidate, position)
        assert (labels[1 + RELATIONS.index("leftmost"):] == -1).all()


def test_anchored_labels_are_the_candidates_relations_to_the_named_anchor():
    scene, position = two_cups_and_a_can(), {k: k for k in range(4)}
    info = {"mentions": {"colour": "red", "kind": "cup"},
            "relation": {"type": "left_of", "anchors": [2]}, "location": None}
    near = sample_relation_labels(sample(info), scene, 1, position)
    far = sample_relation_labels(sample(info, 0), scene, 0, position)
    assert near[0] == RELATIONS.index("left_of")
    assert (own(near, "left_of"), own(near, "next_to"), own(near, "right_of")) == (1, 1, 0)
    assert (own(far, "next_to"), own(far, "right_of")) == (0, 0)
    assert own(near, "between") == -1       # not what this instruction asks
    # no relation named: the last class; an instruction naming an absent kind: nothing known
    plain = sample_relation_labels(sample({"mentions": {"kind": "can"}, "relation": None}),
                                   scene, 2, position)
    assert plain[0] == len(RELATIONS)
    absent = sample_relation_labels(sample({**info, "absent": True}, 0), scene, 1, position)
    assert (absent[1:] == -1).all() and absent[0] == RELATIONS.index("left_of")
    # an anchor the record lost (dropped as a problem) leaves the anchored labels unknown
    lost = sample_relation_labels(sample(info), scene, 1, {0: 0, 1: 1, 3: 3})
    assert own(lost, "left_of") == -1


def test_the_relation_loss_counts_known_labels_only():
    torch.manual_seed(0)
    heads = RelationHeads(8)
    state = torch.randn(3, 8)
    labels = torch.full((3, 1 + len(RELATIONS)), -1)
    assert heads.loss(state, labels).item() == 0.0
    labels[0, 0], labels[0, 1 + RELATIONS.index("leftmost")] = RELATIONS.index("leftmost"), 1
    before = heads.loss(state, labels)
    moved = state.clone()
    moved[1:] += 5.0                          # rows without labels do not count
    assert torch.allclose(heads.loss(moved, labels), before)
    before.backward()
    assert heads.own.weight.grad[RELATIONS.index("leftmost")].abs().sum() > 0
    assert heads.own.weight.grad[RELATIONS.index("rightmost")].abs().sum() == 0


@pytest.fixture(scope="module")
def small_generated(tmp_path_factory):
    path = tmp_path_factory.mktemp("rel")
    generate("tabletop", path, 8, seed=3, progress=False, fractions=(0.5, 0.25, 0.25))
    return path


def recipe(**overrides) -> TrainConfig:
    base = dict(steps=6, batch_size=16, lr=2e-3, eval_every=3, log_every=2, warmup=0.25,
                precision="fp32", listwise=1.0, group_size=8,
                sizes={"train": None, "validation": None, "test": None})
    return TrainConfig(**{**base, **overrides})


def metrics(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def straight_and_resumed(data, tmp_path, aux: TrainConfig) -> tuple[list[dict], list[dict]]:
    """The metrics lines (less the timing) of a run taken straight through (tmp_path/straight)
    and of the same run stopped at step 3 and resumed."""
    cfg = make_config("demo", **MICRO, dropout=0.1)
    train(data, tmp_path / "straight", cfg, aux, progress=False)
    train(data, tmp_path / "resumed", cfg, aux, progress=False, stop_at=3)
    train(data, tmp_path / "resumed", cfg, aux, resume=True, progress=False)
    return tuple([{k: v for k, v in m.items() if k != "samples_per_s"}
                  for m in metrics(tmp_path / name)] for name in ("straight", "resumed"))


def test_a_run_trains_the_relation_heads_beside_the_place_heads_and_resumes_exactly(
        small_generated, tmp_path):
    straight, again = straight_and_resumed(small_generated, tmp_path,
                                           recipe(place_aux=0.5, relation_aux=1.0))
    logged = [m for m in straight if "loss" in m]
    assert all(m["relation_loss"] > 0 and m["place_loss"] > 0 for m in logged)
    assert straight == again
    state = torch.load(tmp_path / "straight" / "latest" / "trainer_state.pt",
                       weights_only=False)
    assert state["relation_heads"]["named.weight"].shape == (len(RELATIONS) + 1,
                                                             MICRO["hidden_size"])


def test_the_relation_loss_needs_data_that_records_meanings(tmp_path):
    toy = make_toy_dataset(tmp_path / "toy", places=True)
    with pytest.raises(DataConfigError, match="--relation-aux needs data"):
        train(toy, tmp_path / "run", make_config("demo", **MICRO), recipe(relation_aux=1.0),
              progress=False)
    assert not (tmp_path / "run" / "metrics.jsonl").exists()
