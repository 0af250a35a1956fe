"""The auxiliary place loss (--place-aux): training-only heads that name places."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from ..data.dataset import DataConfigError, MLUFIDataset


class PlaceHeads(torch.nn.Module):
    """Training-only linear heads on the target token's final state: which place (bin, shelf)
    the instruction names (or that it names none), and which the candidate lies in. Matching the
    two is what "in the upper left box" asks for, but that match is a product of two features a
    model that has not learnt them does not carry: a saddle. Trained on swapped-box pairs alone,
    the demo model that came before these heads stays at log 2; with these two first-order
    targets it leaves it within 300 steps (docs/experiment-log.md). The heads are not part of the
    checkpoint's model."""

    reads = "target_state"

    def __init__(self, hidden_size: int, num_places: int):
        super().__init__()
        self.named = torch.nn.Linear(hidden_size, num_places + 1)  # the last: none named
        self.own = torch.nn.Linear(hidden_size, num_places)

    def loss(self, target_state: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Mean cross-entropy of each head over the samples that have its label; labels [B, 2]
        (named, own), -1: unknown."""
        total = target_state.new_zeros((), dtype=torch.float32)
        for head, column in ((self.named, labels[:, 0]), (self.own, labels[:, 1])):
            known = column >= 0
            if known.any():
                total = total + F.cross_entropy(head(target_state[known]).float(), column[known])
        return total


def place_heads_for(train_set: MLUFIDataset, hidden_size: int) -> tuple[PlaceHeads, np.ndarray]:
    """The heads and the [N, 2] (named, own) place labels of the train split."""
    places = train_set.places()
    named, own = train_set.place_labels(places)
    if not places or (named[named >= 0] == len(places)).all():
        raise DataConfigError(
            f"--place-aux needs data that records where each object lies and which place each "
            f"instruction names (tdu synth data does); {train_set.root} {train_set.split} has "
            f"{len(places)} places and {int(((named >= 0) & (named < len(places))).sum())} "
            f"instructions naming one")
    return PlaceHeads(hidden_size, len(places)), np.stack([named, own], axis=1)
