"""Word-region alignment by optimal transport (UNITER's WRA), solved with IPOT.

IPOT (Xie et al. 2019) is a proximal-point method for the exact OT plan: each outer step
re-weights the kernel exp(-C / beta) by the current plan and runs Sinkhorn-style updates of the
two scaling vectors. Marginals are uniform over the valid words and over the valid regions.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def cosine_cost(text: torch.Tensor, regions: torch.Tensor) -> torch.Tensor:
    """C_ij = 1 - cos(t_i, v_j): [B, m, H] x [B, n, H] -> [B, m, n], in [0, 2]."""
    return 1 - F.normalize(text.float(), dim=-1, eps=1e-5) @ \
        F.normalize(regions.float(), dim=-1, eps=1e-5).transpose(1, 2)


@torch.no_grad()
def ipot(cost: torch.Tensor, text_mask: torch.Tensor, region_mask: torch.Tensor,
         beta: float = 0.5, iterations: int = 50, inner: int = 1) -> torch.Tensor:
    """The transport plan T [B, m, n] (zero on padded words or regions)."""
    valid = (text_mask[:, :, None] & region_mask[:, None, :]).float()
    mu = text_mask.float() / text_mask.sum(1, keepdim=True).clamp_min(1)
    nu = region_mask.float() / region_mask.sum(1, keepdim=True).clamp_min(1)
    kernel = torch.exp(-cost.float() / beta) * valid
    plan = valid.clone()
    b = nu.clone()
    tiny = 1e-30
    for _ in range(iterations):
        q = kernel * plan
        for _ in range(inner):
            a = mu / (q @ b[:, :, None]).squeeze(-1).clamp_min(tiny)
            b = nu / (q.transpose(1, 2) @ a[:, :, None]).squeeze(-1).clamp_min(tiny)
        plan = a[:, :, None] * q * b[:, None, :]
    return plan * valid


def ot_distance(text: torch.Tensor, regions: torch.Tensor, text_mask: torch.Tensor,
                region_mask: torch.Tensor, **kwargs) -> torch.Tensor:
    """[B] Wasserstein distance sum_ij C_ij T_ij with the plan held fixed, so the gradient flows
    through the cost only (as in UNITER)."""
    cost = cosine_cost(text, regions)
    plan = ipot(cost.detach(), text_mask, region_mask, **kwargs)
    return (cost * plan).sum((1, 2))
