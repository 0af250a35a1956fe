"""Exact resume: what trainer_state.pt holds besides the weights, and reading it back.

A run stopped after any saved step and resumed takes the same batches, dropout draws and
learning rates, and writes the same metrics, as one that ran straight through
(tests/test_train.py)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..model.backbone import VisionBackbone
from ..model.checkpoint import CheckpointError, load_checkpoint, load_training_state
from ..model.config import ModelConfig
from ..model.model import TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer
from .aux import AuxLoss
from .run_folder import STATE_FILE
from .selection import UNSELECTED
from .train_config import TrainConfig

# What a saved run used for the settings it predates, where today's default differs.
PREDATES = {"bucket_pool": 0}


class LogWindow:
    """The steps since the last metrics line, (loss, accuracy, samples, *auxiliary losses) each,
    and the time the window opened, for samples per second."""

    def __init__(self, rows: list[tuple] | None = None):
        self.rows = [] if rows is None else rows
        self.opened = time.perf_counter()

    def add(self, row: tuple) -> None:
        self.rows.append(row)

    def restart(self) -> None:
        """Open the window now: the time of an evaluation or a save is not training time."""
        self.opened = time.perf_counter()

    def close(self, step: int, lr: float, grad_norm: torch.Tensor,
              aux_names: list[str] = ()) -> dict:
        """The window's metrics line; the next window opens now."""
        now = time.perf_counter()
        record = {"step": step, "loss": float(np.mean([w[0] for w in self.rows])),
                  "accuracy": float(np.mean([w[1] for w in self.rows])), "lr": lr,
                  "grad_norm": float(grad_norm),
                  "samples_per_s": sum(w[2] for w in self.rows) / max(now - self.opened, 1e-9)}
        for k, name in enumerate(aux_names):
            record[f"{name}_loss"] = float(np.mean([w[3 + k] for w in self.rows]))
        self.rows, self.opened = [], now
        return record


@dataclass
class Progress:
    """Where the loop stands: steps taken, the best evaluation so far, the open log window and
    the wall time of earlier sessions."""

    started: float                     # time.time() at this session's start
    step: int = 0
    best: dict = field(default_factory=lambda: dict(UNSELECTED))
    window: LogWindow = field(default_factory=LogWindow)
    earlier_seconds: float = 0.0

    def wall_seconds(self) -> float:
        return self.earlier_seconds + time.time() - self.started


def resumed(latest: Path, model_config: ModelConfig, cfg: TrainConfig,
            backbone: VisionBackbone | None
            ) -> tuple[TargetDependentUniter, InstructionTokenizer, TrainConfig, dict]:
    """The model, tokenizer, train config and trainer state saved in `latest`; only --steps
    and --select may change on resume (settings the run predates read as it ran them)."""
    if not (latest / STATE_FILE).is_file():
        raise CheckpointError(f"nothing to resume: {latest / STATE_FILE} does not exist")
    model, tokenizer, _ = load_checkpoint(latest, backbone=backbone)
    if model.config != model_config:  # as read, so fields added since take defaults
        raise CheckpointError(f"{latest} was trained with another model config; resume "
                              f"with the same --config")
    state = load_training_state(latest / STATE_FILE)
    saved = {**PREDATES, **state["train_config"]}
    cfg = TrainConfig(**{**saved, "steps": cfg.steps, "select": cfg.select or saved.get("select")})
    return model, tokenizer, cfg, state


def restored(state: dict, optimizer: torch.optim.Optimizer, aux: list[AuxLoss],
             started: float) -> Progress:
    """Load the optimizer, the auxiliary heads and the random state saved in `state`; the RNG
    last, once nothing before the loop draws from it."""
    for a in aux:
        a.heads.load_state_dict(state[f"{a.name}_heads"])
    optimizer.load_state_dict(state["optimizer"])
    torch.set_rng_state(state["torch_rng"])
    return Progress(started, state["step"], state["best"], LogWindow(state["log_window"]),
                    state["wall_seconds"])


def trainer_state(optimizer: torch.optim.Optimizer, progress: Progress, cfg: TrainConfig,
                  aux: list[AuxLoss]) -> dict:
    """What trainer_state.pt holds: everything besides the weights that the next step reads."""
    return {"optimizer": optimizer.state_dict(), "step": progress.step, "best": progress.best,
            "torch_rng": torch.get_rng_state(), "train_config": asdict(cfg),
            "log_window": progress.window.rows, "wall_seconds": progress.wall_seconds(),
            **{f"{a.name}_heads": a.heads.state_dict() for a in aux}}
