"""Padding helpers that turn variable numbers of word pieces and regions into a `Batch`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from .model import Batch


def pad_ids(id_lists: Sequence[Sequence[int]], pad_id: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Right-pad word-piece ids: ([B, T] long, [B, T] bool mask)."""
    longest = max(len(ids) for ids in id_lists)
    ids = torch.full((len(id_lists), longest), pad_id, dtype=torch.long)
    mask = torch.zeros((len(id_lists), longest), dtype=torch.bool)
    for i, row in enumerate(id_lists):
        ids[i, :len(row)] = torch.as_tensor(row, dtype=torch.long)
        mask[i, :len(row)] = True
    return ids, mask


def pad_index(index_lists: Sequence[Sequence[int]]) -> tuple[torch.Tensor, torch.Tensor]:
    """Right-pad region index lists: ([B, N] long pointing at 0 when padded, [B, N] bool)."""
    longest = max(len(ix) for ix in index_lists)
    index = torch.zeros((len(index_lists), longest), dtype=torch.long)
    mask = torch.zeros((len(index_lists), longest), dtype=torch.bool)
    for i, row in enumerate(index_lists):
        index[i, :len(row)] = torch.as_tensor(np.asarray(row), dtype=torch.long)
        mask[i, :len(row)] = True
    return index, mask


def scene_batch(ids: Sequence[int], regions: torch.Tensor, region_loc: torch.Tensor,
                candidates: Sequence[int], regions_encoded: bool = False) -> Batch:
    """One sequence per candidate of a single scene: the same text, every region as context
    (`regions_encoded`: `regions` already holds the region encoder's output)."""
    n = region_loc.shape[0]
    b = len(candidates)
    input_ids, text_mask = pad_ids([ids])
    return Batch(input_ids=input_ids.expand(b, -1), text_mask=text_mask.expand(b, -1),
                 regions=regions, region_loc=region_loc,
                 target_index=torch.as_tensor(list(candidates), dtype=torch.long),
                 context_index=torch.arange(n).expand(b, -1),
                 context_mask=torch.ones((b, n), dtype=torch.bool),
                 regions_encoded=regions_encoded, one_scene=True)
