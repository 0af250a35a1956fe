"""Checkpoint folders: model.safetensors + config.json + the tokenizer they were trained with.

A run folder holds its checkpoints under fixed names: fine-tuning writes RUN/best (the best
validation accuracy) and RUN/latest (where a resume starts), pretraining RUN/backbone. Wherever a
checkpoint is read, RUN means its best/ (or backbone/): see resolve_checkpoint.

Every way a checkpoint can fail to fit the code (missing file, truncated weights, unknown config
field, a parameter of the wrong shape, a different vocabulary) raises CheckpointError naming it.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import torch

from .architectures import build_model
from .backbone import VisionBackbone, describe, same_backbone
from .config import ModelConfig
from .model import TargetDependentUniter
from .tokenizer import InstructionTokenizer, TokenizerError

FORMAT = "tdu-checkpoint"
VERSION = 1
WEIGHTS, CONFIG, TOKENIZER_DIR = "model.safetensors", "config.json", "tokenizer"
# the checkpoints in a run folder: fine-tuning's best and latest, pretraining's backbone (the
# model without its pretraining heads)
BEST_DIR, LATEST_DIR, BACKBONE_DIR = "best", "latest", "backbone"


class CheckpointError(RuntimeError):
    pass


def save_checkpoint(folder: str | Path, model: TargetDependentUniter,
                    tokenizer: InstructionTokenizer, extra: dict[str, Any] | None = None,
                    dtype: torch.dtype | None = None) -> Path:
    """Write a checkpoint; `dtype` (e.g. float16) shrinks a shipped model, None keeps it exact.
    Over an older checkpoint, the files `tdu eval` wrote beside it go: they describe the weights
    being replaced."""
    from safetensors.torch import save_file
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for stale in [*folder.glob("predictions-*.jsonl"), *folder.glob("top1-*.jsonl")]:
        stale.unlink()
    state = {k: (v.to(dtype) if dtype is not None and v.is_floating_point() else v)
             .detach().contiguous().cpu() for k, v in model.state_dict().items()}
    tmp = folder / (WEIGHTS + ".tmp")
    save_file(state, str(tmp), metadata={"format": FORMAT})
    tmp.chmod(0o666 & ~current_umask())  # safetensors writes 0600; the folder's other files
    tmp.replace(folder / WEIGHTS)        # follow the umask. A reader never sees half a file.
    tokenizer.save(folder / TOKENIZER_DIR)
    cfg = model.config
    meta = {
        "format": FORMAT, "version": VERSION,
        "model": cfg.to_dict(),
        "tokenizer": {"name": tokenizer.name, "vocab_size": tokenizer.vocab_size,
                      "fingerprint": tokenizer.fingerprint(), "folder": TOKENIZER_DIR},
        "region_features": {"kind": cfg.region_features, "dim": cfg.feature_dim,
                            "crop_size": cfg.crop_size if cfg.region_features == "cnn" else None,
                            **({"backbone": cfg.backbone} if cfg.backbone else {})},
        "extra": extra or {},
    }
    (folder / CONFIG).write_text(json.dumps(meta, indent=2))
    return folder


def current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def find_checkpoint(path: str | Path) -> Path | None:
    """The checkpoint folder `path` names: itself, a fine-tuning run's best/ or a pretraining
    run's backbone/; None when it is none of them."""
    path = Path(path)
    for folder in (path, path / BEST_DIR, path / BACKBONE_DIR):
        if (folder / CONFIG).is_file():
            return folder
    return None


def resolve_checkpoint(path: str | Path) -> Path:
    """`find_checkpoint`, or CheckpointError saying what was looked for."""
    path = Path(path)
    if not path.is_dir():
        raise CheckpointError(f"checkpoint {path} is not a folder (expected {CONFIG} and "
                              f"{WEIGHTS} inside, or a run folder with {BEST_DIR}/)")
    folder = find_checkpoint(path)
    if folder is None:
        raise CheckpointError(f"checkpoint {path} has no {CONFIG}, and is no run folder: it has "
                              f"no {BEST_DIR}/{CONFIG} (fine-tuning) or {BACKBONE_DIR}/{CONFIG} "
                              f"(pretraining)")
    return folder


def read_meta(folder: str | Path) -> dict[str, Any]:
    """config.json of the checkpoint `folder` names (resolve_checkpoint), checked."""
    path = resolve_checkpoint(folder) / CONFIG
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} is not valid JSON ({exc}); the file may be truncated") \
            from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a tdu checkpoint config (format "
                              f"{meta.get('format') if isinstance(meta, dict) else None!r})")
    if meta.get("version") != VERSION:
        raise CheckpointError(f"{path} has checkpoint version {meta.get('version')}; this tdu "
                              f"reads version {VERSION}")
    for key in ("model", "tokenizer"):
        if key not in meta:
            raise CheckpointError(f"{path} lacks the {key!r} section")
    return meta


def temperature_of(meta: dict[str, Any]) -> float:
    """The temperature `tdu calibrate` stored in a checkpoint's config.json; 1 (the logits as
    trained) for a checkpoint never calibrated."""
    t = meta.get("temperature", 1.0)
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
        raise CheckpointError(f"the checkpoint's temperature is {t!r}; it must be a finite "
                              f"number > 0 (run tdu calibrate --overwrite to fit it again)")
    return float(t)


def write_temperature(folder: str | Path, temperature: float,
                      calibration: dict[str, Any]) -> Path:
    """Store a fitted temperature, and how it was fitted, in the checkpoint's config.json; the
    weights stay as they are. Written whole, then renamed: a reader never sees half a file."""
    folder = resolve_checkpoint(folder)
    meta = read_meta(folder)
    meta["temperature"] = float(temperature)
    temperature_of(meta)
    meta["calibration"] = calibration
    tmp = folder / (CONFIG + ".tmp")
    tmp.write_text(json.dumps(meta, indent=2))
    tmp.replace(folder / CONFIG)
    return folder / CONFIG


def load_checkpoint(folder: str | Path, tokenizer: InstructionTokenizer | None = None,
                    backbone: VisionBackbone | None = None
                    ) -> tuple[TargetDependentUniter, InstructionTokenizer, dict[str, Any]]:
    """(model in eval mode, its tokenizer, the config.json contents) of the checkpoint `folder`
    names (resolve_checkpoint). A model that reads a vision backbone needs that backbone
    (`--backbone DIR`), and only that one."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file
    folder = resolve_checkpoint(folder)
    meta = read_meta(folder)
    temperature_of(meta)
    try:
        config = ModelConfig.from_dict(meta["model"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{folder / CONFIG}: model config does not fit this tdu: {exc}") \
            from exc
    if tokenizer is None:
        tok_dir = folder / meta["tokenizer"].get("folder", TOKENIZER_DIR)
        try:
            tokenizer = InstructionTokenizer(tok_dir if tok_dir.is_dir()
                                             else meta["tokenizer"].get("name"),
                                             max_len=config.max_text_len)
        except TokenizerError as exc:
            raise CheckpointError(f"checkpoint {folder}: {exc}") from exc
    if tokenizer.vocab_size != config.vocab_size:
        raise CheckpointError(f"checkpoint {folder} was trained with a vocabulary of "
                              f"{config.vocab_size} pieces; tokenizer {tokenizer.name} has "
                              f"{tokenizer.vocab_size}")
    want = meta["tokenizer"].get("fingerprint")
    if want and tokenizer.fingerprint() != want:
        raise CheckpointError(f"tokenizer {tokenizer.name} is not the one checkpoint {folder} "
                              f"was trained with (vocabulary fingerprint {tokenizer.fingerprint()}"
                              f" != {want})")
    weights = folder / WEIGHTS
    if not weights.is_file():
        raise CheckpointError(f"checkpoint {folder} has no {WEIGHTS}")
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"{weights} cannot be read ({exc}); the file may be truncated or "
                              f"not a safetensors file") from exc
    model = build_model(config)
    check_backbone(folder, config, backbone)
    if backbone is not None:
        model.region_encoder.attach(backbone)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise CheckpointError(f"{weights} does not fit the model its config describes: "
                              f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
                              f"unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}")
    for name, tensor in expected.items():
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise CheckpointError(f"{weights}: parameter {name} has shape "
                                  f"{list(state[name].shape)} in the file but "
                                  f"{list(tensor.shape)} in the model its config describes")
    model.load_state_dict({k: v.to(expected[k].dtype) for k, v in state.items()})
    return model.eval(), tokenizer, meta


def load_training_state(path: Path) -> dict[str, Any]:
    """A run's resume state (optimizer, schedule, RNG), or CheckpointError when the file is
    truncated or is not one: torch.load's own error is a traceback about zip archives."""
    try:
        state = torch.load(path, weights_only=False)
    except Exception as exc:  # torch raises RuntimeError, EOFError, UnpicklingError, ...
        raise CheckpointError(f"{path} cannot be read ({str(exc).splitlines()[0]}); it may be "
                              f"truncated: start the run anew, or restore the file") from exc
    if not isinstance(state, dict):
        raise CheckpointError(f"{path} is not a tdu training state")
    return state


def check_backbone(folder: Path, config: ModelConfig, backbone: VisionBackbone | None) -> None:
    recorded = config.backbone
    if recorded is None and backbone is not None:
        raise CheckpointError(f"checkpoint {folder} reads region features of its own "
                              f"({config.region_features}), not of a vision backbone: drop "
                              f"--backbone {backbone.folder}")
    if recorded is not None and backbone is None:
        raise CheckpointError(f"checkpoint {folder} was trained on the vision backbone "
                              f"{describe(recorded)}: pass --backbone DIR with that model")
    if recorded is not None and not same_backbone(recorded, backbone):
        raise CheckpointError(f"checkpoint {folder} was trained on the vision backbone "
                              f"{describe(recorded)}; --backbone {backbone.folder} is "
                              f"{describe(backbone.identity)}")


def drop_records_after(log: Path, step: int) -> None:
    """Drop the metrics a killed run logged after the checkpoint it resumes from, so that the
    log reads as one uninterrupted run."""
    if not log.is_file():
        return
    kept = [line for line in log.read_text().splitlines(keepends=True)
            if line.strip() and json.loads(line)["step"] <= step]
    tmp = log.with_suffix(".tmp")
    tmp.write_text("".join(kept))
    tmp.replace(log)
