"""The auxiliary attention loss (--attention-aux): one head of the target token's last layer
trained to look at the objects its instruction compares it with."""

from __future__ import annotations

import numpy as np
import torch

from ..data.dataset import DataConfigError, MLUFIDataset
from ..data.samples import Sample, region_owners
from ..data.synth.semantics import ANCHORED, EXTREMES, Meaning, resolve
from ..data.synth.world import SynthScene
from .relation_aux import record_scene

SUPERVISED_HEAD = 0


def compared_objects(sample: Sample, scene: SynthScene, position: dict[int, int]) -> list[int]:
    """The objects (indices into `scene.objects`) the instruction's relation compares a
    candidate with: the anchors of "left of the blue can" or "between", the look-alikes among
    which an extreme ("on the far left of the upper right box") is the furthest; [] when it
    names no relation, or for an absent-object instruction."""
    relation = sample.info.get("relation")
    if relation is None or sample.info.get("absent"):
        return []
    if relation["type"] in ANCHORED:
        return [position[a] for a in relation["anchors"] if a in position]
    if relation["type"] in EXTREMES:
        where = sample.info.get("location")
        location = None if where is None else (where["type"], where["value"])
        alike = resolve(scene, Meaning.of(sample.info.get("mentions") or {}, location))
        return alike if len(alike) > 1 else []
    return []


class AttentionSupervision(torch.nn.Module):
    """The relation heads (relation_aux.py) made the model read which side a relation names,
    but the anchored relations ("next to", "above") moved least: the target token has to find
    the anchor's regions among the scene's before the geometry values can carry where they lie,
    and the match loss only rewards that second-order. This loss makes it first-order: head
    `SUPERVISED_HEAD` of the target token's last-layer attention is pulled onto the regions of
    the compared objects (-log of the attention mass on them). No parameters of its own."""

    reads = "target_attention"

    def loss(self, attention: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """attention [B, heads, N]: the target token's last-layer attention over the context
        slots; labels [B, 1 + K >= 1 + N]: 1 where the row is supervised, then 1 on the context
        slots of the compared objects' regions."""
        known = labels[:, 0] > 0
        if not known.any():
            return attention.new_zeros((), dtype=torch.float32)
        on = labels[known, 1:1 + attention.shape[-1]].float()
        mass = (attention[known, SUPERVISED_HEAD].float() * on).sum(-1)
        return -torch.log(mass.clamp_min(1e-6)).mean()


def attention_labels(dataset: MLUFIDataset) -> np.ndarray:
    """[N, 1 + K] int8 per sample (K: the most context slots of any image): whether it is
    supervised, then which of its image's context slots lie on a compared object (a region
    covering it with IoU >= 0.5). Rows whose compared objects have no region stay 0."""
    width = max(len(c) for c in dataset.context_slots.values())
    out = np.zeros((len(dataset), 1 + width), np.int8)
    scenes = {name: record_scene(dataset.records[name]) for name in dataset.regions}
    positions = {name: dataset.object_positions(name) for name in dataset.regions}
    owners = {name: region_owners(dataset.records[name], r.boxes)[dataset.context_slots[name]]
              for name, r in dataset.regions.items()}
    for i, s in enumerate(dataset.samples):
        scene = scenes[s.image_file]
        if scene is None or "mentions" not in s.info:
            continue
        on = np.isin(owners[s.image_file], compared_objects(s, scene, positions[s.image_file]))
        if on.any():
            out[i, 0] = 1
            out[i, 1:1 + len(on)] = on
    return out


def attention_supervision_for(train_set: MLUFIDataset, hidden_size: int
                              ) -> tuple[AttentionSupervision, np.ndarray]:
    """The loss and the train split's labels; an error for data that records no relations."""
    labels = attention_labels(train_set)
    if not labels[:, 0].any():
        raise DataConfigError(
            f"--attention-aux needs data that records objects' attributes and what each "
            f"instruction's relation compares (tdu synth data does); {train_set.root} "
            f"{train_set.split} records none")
    return AttentionSupervision(), labels
