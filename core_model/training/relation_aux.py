"""The auxiliary relation loss (--relation-aux): training-only heads that name relations."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..data.dataset import DataConfigError, MLUFIDataset
from ..data.pfnpic import ImageRecord
from ..data.samples import Sample
from ..data.synth import room, tabletop
from ..data.synth.semantics import ANCHORED, EXTREMES, Meaning, relation_truth, resolve
from ..data.synth.world import SceneObject, SynthScene

RELATIONS = ANCHORED + EXTREMES          # the named head's last class: no relation named
SINGLE_ANCHOR = tuple(r for r in ANCHORED if r != "between")
NEAR_SHARE = {"tabletop": tabletop.NEAR_SHARE, "room": room.NEAR_SHARE}


class RelationHeads(torch.nn.Module):
    """Training-only linear heads on the target token's final state: which relation the
    instruction names (or none), and for each relation whether the candidate stands in it:
    to the anchor objects the instruction names, or, for an extreme ("on the far left of"),
    among the objects in its place that the instruction's attribute words fit. "The cup left of
    the can" matches a product of the two, the same saddle as the box words that `PlaceHeads`
    (place_aux.py) gets the model out of; every model trained without these heads read
    extremes at chance (docs/experiment-log.md). Not part of the checkpoint's model."""

    reads = "target_state"

    def __init__(self, hidden_size: int):
        super().__init__()
        self.named = torch.nn.Linear(hidden_size, len(RELATIONS) + 1)
        self.own = torch.nn.Linear(hidden_size, len(RELATIONS))

    def loss(self, target_state: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of the named relation plus the mean binary cross-entropy of each
        relation the candidate is known to stand in or not; labels [B, 1 + R], -1: unknown."""
        total = target_state.new_zeros((), dtype=torch.float32)
        named = labels[:, 0]
        if (named >= 0).any():
            total = total + F.cross_entropy(self.named(target_state[named >= 0]).float(),
                                            named[named >= 0])
        own = labels[:, 1:]
        if (own >= 0).any():
            total = total + F.binary_cross_entropy_with_logits(
                self.own(target_state).float()[own >= 0], own[own >= 0].float())
        return total


def record_scene(record: ImageRecord) -> SynthScene | None:
    """The record's objects as the generator's semantics reads them (only their attributes,
    boxes and the scene's "near" distance); None where the data does not record them."""
    domain = record.extra.get("domain")
    objects = []
    for o in record.objects:
        attributes = o.extra.get("attributes") or {}
        if domain not in NEAR_SHARE or "kind" not in o.extra or "colour" not in attributes:
            return None
        x1, y1, x2, y2 = (float(v) for v in o.box_xyxy)
        objects.append(SceneObject(o.extra["kind"], attributes["colour"],
                                   attributes.get("pattern", "plain"),
                                   attributes.get("size", "medium"), attributes.get("place", ""),
                                   box=(x1, y1, x2, y2)))
    return SynthScene(domain, np.zeros((record.height, record.width, 0), np.uint8), objects,
                      (), near=NEAR_SHARE[domain] * record.width)


def _truth(value: bool | None) -> int:
    return -1 if value is None else int(value)


def sample_relation_labels(sample: Sample, scene: SynthScene, candidate: int,
                           position: dict[int, int]) -> np.ndarray:
    """[1 + R] labels of one sample: the relation its instruction names (len(RELATIONS): none),
    then whether the candidate's object (`candidate`, an index into `scene.objects`; -1: none)
    stands in each relation; -1 where unknown. `position` maps an object's index in its jsonl
    line, which the instruction info's anchors use, to its place in `scene.objects`."""
    labels = np.full(1 + len(RELATIONS), -1, np.int64)
    relation = sample.info.get("relation")
    labels[0] = len(RELATIONS) if relation is None else RELATIONS.index(relation["type"])
    if candidate < 0 or sample.info.get("absent"):
        return labels
    own = labels[1:]
    if relation is not None and relation["type"] in ANCHORED:
        anchors = tuple(position.get(a, -1) for a in relation["anchors"])
        if min(anchors) >= 0:
            for kind in ((relation["type"],) if relation["type"] == "between" else SINGLE_ANCHOR):
                own[RELATIONS.index(kind)] = _truth(relation_truth(
                    scene, candidate, (kind, anchors[:2 if kind == "between" else 1])))
    mentions = sample.info.get("mentions") or {}
    place = ("place", scene.objects[candidate].place)
    alike = resolve(scene, Meaning.of(mentions, place))
    if candidate in alike and len(alike) > 1:
        for kind in EXTREMES:
            found = resolve(scene, Meaning.of(mentions, place, (kind, ())), alike)
            own[RELATIONS.index(kind)] = (0 if candidate not in found else
                                          1 if len(found) == 1 else -1)
    return labels


def relation_labels(dataset: MLUFIDataset) -> np.ndarray:
    """[N, 1 + R] `sample_relation_labels` of every sample (all -1 where the data does not
    record objects' attributes and instruction meanings, as only generated data does)."""
    out = np.full((len(dataset), 1 + len(RELATIONS)), -1, np.int64)
    scenes = {name: record_scene(dataset.records[name]) for name in dataset.regions}
    positions = {name: dataset.object_positions(name) for name in dataset.regions}
    for i, (s, candidate) in enumerate(zip(dataset.samples, dataset.candidate_objects(),
                                           strict=True)):
        scene = scenes[s.image_file]
        if scene is not None and "mentions" in s.info:
            out[i] = sample_relation_labels(s, scene, int(candidate), positions[s.image_file])
    return out


def relation_heads_for(train_set: MLUFIDataset, hidden_size: int
                       ) -> tuple[RelationHeads, np.ndarray]:
    """The heads and the train split's labels; an error for data that records no relations."""
    labels = relation_labels(train_set)
    if not (labels[:, 1:] >= 0).any():
        raise DataConfigError(
            f"--relation-aux needs data that records objects' attributes and what each "
            f"instruction means (tdu synth data does); {train_set.root} {train_set.split} "
            f"records none")
    return RelationHeads(hidden_size), labels
