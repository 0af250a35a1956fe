"""`tdu pretrain`: UNITER's MLM, MRM (MRFR + MRC-kl) and ITM with OT alignment."""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from ..model.config import make_config
from ..runtime.precision import add_dtype_argument
from ..training.pretrain import PretrainConfig, pretrain
from .flags import add_flags, from_flags
from .train import parse_overrides


def add_arguments(p: argparse.ArgumentParser) -> None:
    """PretrainConfig's flags (core_model/cli/flags.py) and those of the run around it."""
    p.add_argument("--data", nargs="+", required=True,
                   help="PFN-PIC-layout folders; their train splits form the corpus (keep the "
                        "fine-tuning test images out of it)")
    p.add_argument("--config", default="paper", help="paper, demo or a JSON file")
    p.add_argument("--out", required=True, help="run folder; RUN/backbone is what --init reads")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    add_flags(p, PretrainConfig)
    add_dtype_argument(p)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--stop-at", type=int, default=None)
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    model_config = make_config(args.config, **parse_overrides(args.set))
    cfg = from_flags(PretrainConfig, args, precision=args.dtype)
    summary = pretrain(args.data, args.out, model_config, cfg, resume=args.resume,
                       progress=not args.no_progress, stop_at=args.stop_at,
                       command="tdu " + shlex.join(sys.argv[1:]))
    print(json.dumps(summary, indent=2))
    return 0
