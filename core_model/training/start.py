"""Where a model's weights start: a checkpoint or pretraining run (--init), the text model's
weights otherwise, another run's region CNN (--region-encoder), a UNITER state dict
(--init-uniter). Fine-tuning and pretraining share it."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from ..model.architectures import build_model
from ..model.backbone import VisionBackbone, attached_backbone
from ..model.checkpoint import CheckpointError, load_checkpoint, resolve_checkpoint
from ..model.config import ModelConfig
from ..model.model import TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer
from .text_init import apply_text_init
from .train_config import TrainConfig
from .uniter_init import apply_uniter_init

# Config switches whose modules a model may add on top of an --init that lacks them.
GROWABLE = ("geometry_bias", "geometry_gates", "geometry_values", "pointer")


def initial_model(model_config: ModelConfig, cfg: TrainConfig, tokenizer: InstructionTokenizer,
                  backbone: VisionBackbone | None = None) -> TargetDependentUniter:
    """The model a run starts from, its fresh weights drawn under cfg.seed."""
    torch.manual_seed(cfg.seed)
    model = build_model(model_config)
    if backbone is not None:
        model.region_encoder.attach(backbone)
    start_weights(model, cfg.init, cfg.region_encoder_init, tokenizer)
    return model


def uniter_start(model: TargetDependentUniter, cfg: TrainConfig, out: Path | None) -> None:
    """--init-uniter: copy what fits; with `out` (rank 0), write the report of every key to
    OUT/uniter_init.txt and say on stderr what did not fit."""
    if cfg.init:
        raise ValueError("--init and --init-uniter both say where the model starts: pick one")
    report = apply_uniter_init(model, cfg.init_uniter, cfg.uniter_layers)
    if out is None:
        return
    out.mkdir(parents=True, exist_ok=True)
    (out / "uniter_init.txt").write_text(report.text())
    print(f"--init-uniter {cfg.init_uniter}: {len(report.used)} tensors copied, "
          f"{len(report.unfit)} not fitting, {len(report.skipped)} keys skipped (every key in "
          f"{out / 'uniter_init.txt'})", file=sys.stderr)
    for line in report.unfit:
        print(f"  not fitting: {line}", file=sys.stderr)


def start_weights(model: TargetDependentUniter, init: str | None,
                  region_encoder_init: str | None, tokenizer: InstructionTokenizer) -> None:
    """What fine-tuning and pretraining start from: a run or checkpoint (else the text model's
    weights), then optionally another run's region CNN."""
    if init:
        init_from(model, init, tokenizer)
    else:
        apply_text_init(model, tokenizer)
    if region_encoder_init:
        region_encoder_from(model, region_encoder_init)


def region_encoder_from(model: TargetDependentUniter, path: str | Path) -> None:
    """Take only the region CNN of another run, the way the paper swaps in a Faster R-CNN
    fine-tuned on each dataset under a transformer pretrained on generic features."""
    folder = resolve_checkpoint(path)
    source, _, _ = load_checkpoint(folder, backbone=attached_backbone(model))
    keys = ("region_features", "cnn_channels", "feature_dim", "crop_size", "backbone",
            "backbone_trainable")
    differ = [k for k in keys if source.config.to_dict().get(k) != model.config.to_dict().get(k)]
    if differ:
        raise CheckpointError(f"the region encoder in {folder} does not fit the model being "
                              f"trained: {', '.join(differ)} differ")
    model.region_encoder.load_state_dict(source.region_encoder.state_dict())


def init_from(model: TargetDependentUniter, path: str | Path,
              tokenizer: InstructionTokenizer) -> None:
    """Start from a checkpoint, a fine-tuning run's best/, or a pretraining run's backbone/
    checkpoint (its ITM head initialises the classifier: same shape, same meaning). The configs
    must agree, except that the model may add a GROWABLE module the source lacks: each starts
    at zero, so the grown model starts out computing the source's function."""
    folder = resolve_checkpoint(path)
    source, source_tokenizer, _ = load_checkpoint(folder, backbone=attached_backbone(model))
    here, there = model.config.to_dict(), source.config.to_dict()
    grown = [k for k in GROWABLE if here[k] and not there[k]]
    differ = {k: (v, here[k]) for k, v in there.items()
              if k not in ("dropout", "attention_dropout", *grown) and here[k] != v}
    if differ:
        raise CheckpointError(f"--init {folder} does not fit the model being trained: " + ", ".join(
            f"{k} is {a} there, {b} here" for k, (a, b) in differ.items()))
    if source_tokenizer.fingerprint() != tokenizer.fingerprint():
        raise CheckpointError(f"--init {folder} was trained with another vocabulary")
    new = {k: v for k, v in model.state_dict().items() if k.split(".")[0] in grown}
    model.load_state_dict({**source.state_dict(), **new})
