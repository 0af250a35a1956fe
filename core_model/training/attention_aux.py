"""The auxiliary attention loss (--attention-aux): one head of the target token's last layer
trained to look at the objects its instruction compares it with."""

from __future__ import annotations

import numpy as np
import torch

from ..data.dataset import DataConfigError, MLUFIDataset
from ..data.samples import Sample, region_owners
from ..data.synth.semantics import ANCHORED, EXTREMES, Meaning, resolve
from ..data.synth.world import SynthScene
from ..model.model import Batch, TargetDependentUniter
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
    the compared objects (-log of the attention mass on them). No parameters of its own.

    Taught on extremes, whose compared objects are the target's look-alikes, the head learnt to
    look at look-alikes on every instruction, and room's location instructions lost by it
    (docs/experiment-log.md). With `hold` > 0 and the `reference` model (the run's --init), the
    head's attention on the rows the loss does not supervise is also held where the reference
    put it: `hold` times KL(reference || head) over the context slots and the rest of the row."""

    reads = "target_attention"

    def __init__(self, hold: float = 0.0, reference: TargetDependentUniter | None = None):
        super().__init__()
        if hold > 0 and reference is None:
            raise ValueError("holding the attention needs the model it started from")
        self.hold = hold
        # a tuple, so the frozen reference is neither a submodule trained nor saved with the heads
        self.reference = (reference.eval().requires_grad_(False),) if hold > 0 else ()

    def reference_attention(self, batch: Batch) -> torch.Tensor | None:
        """The reference model's target-token attention of the supervised head over the
        batch's context slots [B, N], or None when nothing is held."""
        if not self.reference:
            return None
        with torch.no_grad():
            out = self.reference[0](batch, output_attentions=True)
        return out.attentions[-1][:, SUPERVISED_HEAD, batch.layout.target, batch.layout.context]

    def loss(self, attention: torch.Tensor, labels: torch.Tensor,
             reference: torch.Tensor | None = None) -> torch.Tensor:
        """attention [B, heads, N]: the target token's last-layer attention over the context
        slots; labels [B, 1 + K >= 1 + N]: 1 where the row is supervised, then 1 on the context
        slots of the compared objects' regions; reference [B, N]: what the held head should
        keep on the unsupervised rows."""
        known = labels[:, 0] > 0
        total = attention.new_zeros((), dtype=torch.float32)
        if known.any():
            on = labels[known, 1:1 + attention.shape[-1]].float()
            mass = (attention[known, SUPERVISED_HEAD].float() * on).sum(-1)
            total = total - torch.log(mass.clamp_min(1e-6)).mean()
        if reference is not None and (~known).any():
            total = total + self.hold * held_divergence(
                reference[~known].float(), attention[~known, SUPERVISED_HEAD].float())
        return total


def held_divergence(reference: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
    """Mean KL(reference || attention) of rows [R, N] of attention over context slots, each
    completed by one bin holding the rest of its mass (what the row gives the words)."""
    def completed(p: torch.Tensor) -> torch.Tensor:
        return torch.cat([p, (1 - p.sum(-1, keepdim=True)).clamp_min(0)], -1)
    p, q = completed(reference), completed(attention)
    return (torch.xlogy(p, p) - torch.xlogy(p, q.clamp_min(1e-8))).sum(-1).mean()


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


def attention_supervision_for(train_set: MLUFIDataset, hidden_size: int, hold: float = 0.0,
                              reference: TargetDependentUniter | None = None
                              ) -> tuple[AttentionSupervision, np.ndarray]:
    """The loss and the train split's labels; an error for data that records no relations."""
    labels = attention_labels(train_set)
    if not labels[:, 0].any():
        raise DataConfigError(
            f"--attention-aux needs data that records objects' attributes and what each "
            f"instruction's relation compares (tdu synth data does); {train_set.root} "
            f"{train_set.split} records none")
    return AttentionSupervision(hold, reference), labels
