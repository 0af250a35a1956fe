"""DDP on the CPU: the process group under torchrun (gloo) and what the ranks agree on."""

from __future__ import annotations

import os

import torch
import torch.distributed as dist


def distributed() -> tuple[int, int]:
    """(rank, world size); starts the gloo process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def mean_over_ranks(values: torch.Tensor, world: int) -> torch.Tensor:
    """`values` averaged over the ranks, in place: the global batch's figures, not one shard's."""
    if world > 1:
        dist.all_reduce(values)
        values /= world
    return values


def ranks_max_difference(model: torch.nn.Module) -> float:
    """Largest |weight - rank 0's weight| over all ranks: 0.0 when DDP kept one model."""
    worst = torch.zeros(())
    for p in model.parameters():
        reference = p.detach().clone()
        dist.broadcast(reference, src=0)
        worst = torch.maximum(worst, (p.detach() - reference).abs().max())
    dist.all_reduce(worst, op=dist.ReduceOp.MAX)
    return float(worst)
