"""The listwise loss: the target against its scene's other candidates, the way a user sees it.

The paper's loss asks each (instruction, candidate) pair for p > 0.5 on its own, so several
look-alikes can all pass; the viewer shows the argmax. Here a group holds one instruction's
candidates (core_model/data/samples.py `image_groups`) and the loss is the cross-entropy of a
softmax over the group's log-odds s_i = logit_1 - logit_0 plus a "none of them" option fixed
at s = 0:

    P(i is meant) = exp(s_i) / (1 + sum_j exp(s_j)),   P(none) = 1 / (1 + sum_j exp(s_j)).

With the null option, a group of an instruction naming an absent object (no positive) has a
target too, and winning over it means s > 0, p > 0.5: the same threshold the paper's metric
and the viewer's "nothing above 0.5" state use.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def listwise_loss(logits: torch.Tensor, groups: torch.Tensor, labels: torch.Tensor
                  ) -> torch.Tensor:
    """Mean over groups of -log P(the group's positive), or -log P(none) for a group with no
    positive. logits [B, 2]; groups [B] group ids 0..G-1; labels [B] (at most one 1 per
    group, as `image_groups` builds them)."""
    s = (logits[:, 1] - logits[:, 0]).float()
    count = int(groups.max()) + 1
    # log(1 + sum exp s) per group: the null option's 0 joins the group's log-sum-exp
    peak = torch.zeros(count, dtype=s.dtype).scatter_reduce(0, groups, s.detach(), "amax")
    total = torch.exp(-peak).scatter_add(0, groups, torch.exp(s - peak[groups]))
    log_norm = peak + torch.log(total)
    positive = torch.zeros(count, dtype=s.dtype).scatter_add(0, groups, s * (labels == 1))
    return (log_norm - positive).mean()


def balanced_pair_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """The paper's two-way cross-entropy with positives and negatives weighted equally: a
    group holds one positive to several negatives, and the per-pair decision at 0.5 should
    keep the balance the paper's pairs have."""
    each = F.cross_entropy(logits.float(), labels, reduction="none")
    positive = labels == 1
    parts = [each[mask].mean() for mask in (positive, ~positive) if mask.any()]
    return torch.stack(parts).mean()
