"""Padding helpers that turn variable numbers of word pieces and regions into a `Batch`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from .model import Batch


def pad_ids(id_lists: Sequence[Sequence[int]], pad_id: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Right-pad word-piece ids: ([B, T] long, [B, T] bool mask)."""
    mask = _left_mask(id_lists)
    ids = np.full(mask.shape, pad_id, dtype=np.int64)
    ids[mask] = _flat(id_lists)
    return torch.from_numpy(ids), torch.from_numpy(mask)


def pad_index(index_lists: Sequence[Sequence[int]]) -> tuple[torch.Tensor, torch.Tensor]:
    """Right-pad region index lists: ([B, N] long pointing at 0 when padded, [B, N] bool)."""
    mask = _left_mask(index_lists)
    index = np.zeros(mask.shape, dtype=np.int64)
    index[mask] = _flat(index_lists)
    return torch.from_numpy(index), torch.from_numpy(mask)


def _left_mask(rows: Sequence[Sequence[int]]) -> np.ndarray:
    """[B, longest] bool, True over each row's own entries. Whole-array numpy work: a tensor
    per row cost 5 ms of host time per training batch of 64 (bench/bench_train.py --profile)."""
    lengths = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    return np.arange(lengths.max()) < lengths[:, None]


def _flat(rows: Sequence[Sequence[int]]) -> np.ndarray:
    return np.concatenate([np.asarray(r, dtype=np.int64) for r in rows])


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
