"""One optimizer step of fine-tuning, and the batches the steps take in turn."""

from __future__ import annotations

import torch
import torch.distributed as dist

from ..data.dataset import MLUFIDataset, training_order
from ..model.model import Batch, ModelOutput, TargetDependentUniter
from .aux import AuxLoss
from .listwise import balanced_pair_loss, listwise_loss
from .train_config import TrainConfig


def set_region_encoder_frozen(model: TargetDependentUniter, frozen: bool) -> None:
    for p in model.region_encoder.parameters():
        p.requires_grad_(not frozen)


def train_mode(model: TargetDependentUniter, frozen_region_encoder: bool) -> None:
    """Dropout on; a frozen region encoder stays in eval mode (its BatchNorm statistics fixed)."""
    model.train()
    if frozen_region_encoder:
        model.region_encoder.eval()


class Batches:
    """The train split's batches in `training_order`, looked up by step, so a resumed run takes
    the same ones; each rank takes its shard of a batch."""

    def __init__(self, dataset: MLUFIDataset, cfg: TrainConfig, rank: int = 0, world: int = 1):
        self.dataset, self.cfg, self.rank, self.world = dataset, cfg, rank, world
        if dataset.group_size and (cfg.batch_size // world) % dataset.group_size:
            raise ValueError(f"each of {world} processes takes {cfg.batch_size // world} "
                             f"samples, not whole groups of {dataset.group_size}")
        self.per_epoch = len(training_order(dataset, cfg.batch_size, 0, cfg.seed, cfg.per_image))
        self.epoch, self.order = -1, []

    def shard(self, step: int) -> list[int]:
        """This rank's sample indices of the batch for `step`."""
        epoch, position = divmod(step, self.per_epoch)
        if epoch != self.epoch:
            self.order = training_order(self.dataset, self.cfg.batch_size, epoch, self.cfg.seed,
                                        self.cfg.per_image, self.cfg.bucket_pool)
            self.epoch = epoch
        indices = self.order[position]
        size = len(indices) // self.world
        return indices[self.rank * size:(self.rank + 1) * size]


def aux_value(a: AuxLoss, out: ModelOutput, batch: Batch, labels: torch.Tensor
              ) -> torch.Tensor:
    """An auxiliary loss on what it reads: the target token's final state [B, H], or its
    attention over the context slots [B, heads, N]: the pointer's where the model has one (as
    one head), else the last layer's (with a held reference's)."""
    layout = batch.layout
    if a.heads.reads == "target_attention":
        if out.pointer is not None:
            return a.heads.loss(out.pointer[:, None], labels)
        attention = out.attentions[-1][:, :, layout.target, layout.context]
        return a.heads.loss(attention, labels, a.heads.reference_attention(batch))
    return a.heads.loss(out.hidden[:, layout.target], labels)


def train_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: Batch, lr: float,
               cfg: TrainConfig, amp: torch.autocast,
               aux: list[tuple[AuxLoss, torch.Tensor]] = (), world: int = 1
               ) -> tuple[ModelOutput, torch.Tensor, torch.Tensor]:
    """One optimizer step as `tdu train` takes it (bench/bench_train.py times this function):
    (the model's output, [len(aux)] auxiliary losses, the gradient norm before clipping).
    `aux`: each auxiliary loss with the batch's labels; `model` may be DDP-wrapped."""
    for group in optimizer.param_groups:
        group["lr"] = lr * group.get("lr_scale", 1.0)
    with amp:
        attention = any(a.heads.reads == "target_attention" for a, _ in aux)
        pointer = getattr(model, "module", model).config.pointer
        out = model(batch, output_hidden=bool(aux), output_attentions=attention and not pointer)
        loss = out.loss
        if batch.groups is not None:
            loss = (balanced_pair_loss(out.logits, batch.labels)
                    + cfg.listwise * listwise_loss(out.logits, batch.groups, batch.labels))
        aux_values = [aux_value(a, out, batch, labels) for a, labels in aux]
        for (a, _), value in zip(aux, aux_values, strict=True):
            loss = loss + a.weight * value
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if world > 1:  # the heads are outside DDP: average their gradients here
        for a, _ in aux:
            for p in a.heads.parameters():
                dist.all_reduce(p.grad)
                p.grad /= world
    grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
    optimizer.step()
    values = torch.stack([v.detach() for v in aux_values]) if aux else torch.zeros(0)
    return out, values, grad_norm
