"""`tdu train`: fine-tune with the paper's recipe; `--seeds N` reports mean +- std like Table II."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from ..model.checkpoint import LATEST_DIR
from ..model.config import make_config
from ..runtime.precision import add_dtype_argument
from ..training.train import seeds_summary, train
from ..training.train_config import TrainConfig
from .flags import add_flags, from_flags


def parse_overrides(items: list[str]) -> dict:
    """--set key=value for model config fields; values are read as JSON when they parse."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set wants key=value, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """TrainConfig's flags (core_model/cli/flags.py) and those of the run around it."""
    p.add_argument("--data", required=True, help="PFN-PIC-layout folder (real or `tdu synth`)")
    p.add_argument("--config", default="paper", help="paper, demo or a JSON file")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a model config field, e.g. --set num_layers=4")
    add_flags(p, TrainConfig)
    beta1, beta2 = TrainConfig().betas
    p.add_argument("--beta1", type=float, default=beta1)
    p.add_argument("--beta2", type=float, default=beta2)
    p.add_argument("--dropout", type=float, default=None, help="hidden and attention dropout")
    p.add_argument("--seeds", type=int, default=1, help="train N seeds (seed, seed+1, ...)")
    add_dtype_argument(p)
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    p.add_argument("--stop-at", type=int, default=None,
                   help="leave after this step, resumable with --resume")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads (default: torch's choice; 1 is faster on a busy machine)")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    overrides = parse_overrides(args.set)
    if args.dropout is not None:
        overrides.update(dropout=args.dropout, attention_dropout=args.dropout)
    model_config = make_config(args.config, **overrides)
    cfg = from_flags(TrainConfig, args, betas=(args.beta1, args.beta2), precision=args.dtype)
    if cfg.uniter_layers and not cfg.init_uniter:
        raise ValueError("--layers chooses UNITER layers: it goes with --init-uniter FILE")
    if args.seeds == 1:
        summary = train(args.data, args.out, model_config, cfg, resume=args.resume,
                        progress=not args.no_progress, stop_at=args.stop_at,
                        command="tdu " + shlex.join(sys.argv[1:]))
        print(json.dumps(summary, indent=2))
        return 0
    summaries = []
    for k in range(args.seeds):
        seed_cfg = replace(cfg, seed=cfg.seed + k)
        folder = Path(args.out) / f"seed{cfg.seed + k}"
        resume = args.resume and (folder / LATEST_DIR).is_dir()
        summaries.append(train(args.data, folder, model_config, seed_cfg, resume=resume,
                               progress=not args.no_progress))
    result = seeds_summary(summaries)
    (Path(args.out) / "seeds.json").write_text(json.dumps(result, indent=2))
    print(f"test accuracy over {result['seeds']} seeds: {100 * result['test_accuracy_mean']:.1f}"
          f" +- {100 * result['test_accuracy_std']:.1f} %")
    return 0
