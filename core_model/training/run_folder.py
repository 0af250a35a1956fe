"""A fine-tuning run's folder, written by rank 0 only:

  train_config.json      the command (and the commands that resumed it), model and train
                         configs, data, world size, split sizes
  metrics.jsonl          one JSON object per log step and per evaluation
  latest/                checkpoint + trainer_state.pt (optimizer, schedule, data position, RNG)
  best/                  checkpoint at the best validation figure so far (--select)
  (each checkpoint also has lexicon.json: the training words that typos are mended to)
  summary.json           written at the end: best step, what picked it, its validation and
                         test accuracy
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import torch

from ..data.spelling import LexiconError, frequent_words, write_lexicon
from ..model.checkpoint import drop_records_after, save_checkpoint
from ..model.model import TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer

STATE_FILE = "trainer_state.pt"


class Run:
    """The run folder: metrics log, JSON files and checkpoints; on other ranks, nothing."""

    def __init__(self, out: Path, rank: int, words: Counter | None = None, source: str = ""):
        """`words`: the training instructions' word counts, for each checkpoint's lexicon
        (none where no word is frequent enough to trust)."""
        self.out, self.rank, self.source = out, rank, source
        try:
            self.lexicon = frequent_words(words, source) if words else None
        except LexiconError:
            self.lexicon = None
        if rank == 0:
            out.mkdir(parents=True, exist_ok=True)

    def log(self, record: dict) -> None:
        if self.rank == 0:
            with open(self.out / "metrics.jsonl", "a") as f:
                f.write(json.dumps(record) + "\n")

    def drop_records_after(self, step: int) -> None:
        """A resumed run forgets what it logged after its last saved step."""
        if self.rank == 0:
            drop_records_after(self.out / "metrics.jsonl", step)

    def write(self, name: str, content: dict) -> None:
        if self.rank == 0:
            (self.out / name).write_text(json.dumps(content, indent=2))

    def note_resume(self, command: str | None) -> None:
        """train_config.json lists the commands that resumed the run, so that its card can
        say how it got to its last step."""
        path = self.out / "train_config.json"
        if self.rank == 0 and command and path.is_file():
            config = json.loads(path.read_text())
            config["resumed"] = [*config.get("resumed", []), command]
            self.write("train_config.json", config)

    def save(self, name: str, model: TargetDependentUniter, tokenizer: InstructionTokenizer,
             extra: dict, state: dict | None = None) -> None:
        """A checkpoint in OUT/name, with the trainer state beside it when given."""
        if self.rank != 0:
            return
        folder = save_checkpoint(self.out / name, model, tokenizer, extra=extra)
        if self.lexicon:
            write_lexicon(folder, self.lexicon, self.source)
        if state is not None:
            tmp = folder / (STATE_FILE + ".tmp")
            torch.save(state, tmp)
            tmp.replace(folder / STATE_FILE)
