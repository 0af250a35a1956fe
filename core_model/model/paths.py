"""Where tdu looks for checkpoints: an explicit path, $TDU_CHECKPOINT, then the shipped demo."""

from __future__ import annotations

import os
from pathlib import Path

BUNDLED_DEMO = Path(__file__).parents[1] / "demo_model"


def checkpoint_search_path() -> list[tuple[str, Path | None]]:
    env = os.environ.get("TDU_CHECKPOINT")
    return [("$TDU_CHECKPOINT", Path(env) if env else None), ("shipped demo model", BUNDLED_DEMO)]


def default_checkpoint() -> Path:
    from .checkpoint import CheckpointError, find_checkpoint
    for _, path in checkpoint_search_path():
        found = None if path is None else find_checkpoint(path)
        if found is not None:
            return found
    raise CheckpointError(f"no default checkpoint: $TDU_CHECKPOINT is not set and the shipped demo "
                          f"model is missing from {BUNDLED_DEMO} (pass --checkpoint DIR)")
