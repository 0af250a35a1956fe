"""AdamW and its schedule, as UNITER fine-tunes (and as tdu pretrain uses them too)."""

from __future__ import annotations

import torch

from .start import GROWABLE
from .train_config import TrainConfig


def learning_rate(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up, then linear decay to zero (UNITER's warmup_linear)."""
    warm = max(1, int(cfg.warmup * cfg.steps))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    return cfg.lr * max(1e-8 / cfg.lr, (cfg.steps - step) / max(1, cfg.steps - warm))


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """AdamW; no weight decay on biases, LayerNorms and other 1-d parameters; the learning rate
    of the modules a model may grow from zero (start.GROWABLE: the geometry bias, gates and
    values, the pointer) scaled by cfg.geometry_lr_scale (`lr_scale` of their groups)."""
    geometry = {id(p) for name in GROWABLE
                if getattr(model, name, None) is not None
                for p in getattr(model, name).parameters()}
    trainable = [p for p in model.parameters() if p.requires_grad]
    groups = [{"params": [p for p in trainable if (id(p) in geometry) == is_bias
                          and (p.ndim >= 2) == decays],
               "weight_decay": cfg.weight_decay if decays else 0.0,
               "lr_scale": getattr(cfg, "geometry_lr_scale", 1.0) if is_bias else 1.0}
              for is_bias in (False, True) for decays in (True, False)]
    return torch.optim.AdamW([g for g in groups if g["params"]], lr=cfg.lr, betas=cfg.betas,
                             eps=cfg.eps, fused=True)
