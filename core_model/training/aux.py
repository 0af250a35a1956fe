"""Training-only auxiliary losses beside the match loss: heads naming the places an instruction
and a candidate are in (place_aux.py) and the relations between them (relation_aux.py), and
attention pulled onto what a relation compares (attention_aux.py)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
import torch

from ..data.dataset import MLUFIDataset
from ..model.model import TargetDependentUniter
from .attention_aux import attention_supervision_for
from .place_aux import place_heads_for
from .relation_aux import relation_heads_for
from .train_config import TrainConfig


@dataclass
class AuxLoss:
    name: str                 # logged as {name}_loss, saved as {name}_heads in trainer_state.pt
    heads: torch.nn.Module    # .loss(what it reads, labels) -> a scalar; .reads: which output
    labels: np.ndarray        # [N, C] per train sample
    weight: float


def aux_losses(optimizer: torch.optim.Optimizer, train_set: MLUFIDataset, hidden_size: int,
               cfg: TrainConfig, reference: TargetDependentUniter | None = None
               ) -> list[AuxLoss]:
    """The losses cfg asks for (--place-aux, --relation-aux, --attention-aux), each drawn under
    its own seed apart from the run's random stream (so the run's dropout draws are those of a
    run without them); `optimizer` trains their heads' parameters without weight decay.
    `reference`: the frozen --init model that --attention-hold holds the attention to."""
    attention = partial(attention_supervision_for, hold=cfg.attention_hold, reference=reference)
    wanted = [("place", cfg.place_aux, place_heads_for),
              ("relation", cfg.relation_aux, relation_heads_for),
              ("attention", cfg.attention_aux, attention)]
    out = []
    for k, (name, weight, build) in enumerate(wanted):
        if weight <= 0:
            continue
        with torch.random.fork_rng():
            torch.manual_seed(cfg.seed + k)
            heads, labels = build(train_set, hidden_size)
        if list(heads.parameters()):
            optimizer.add_param_group({"params": list(heads.parameters()),
                                       "weight_decay": 0.0, "lr_scale": 1.0})
        out.append(AuxLoss(name, heads, labels, weight))
    return out
