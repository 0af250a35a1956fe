"""`tdu experiment table2`: every method of Table II on both domains, several seeds."""

from __future__ import annotations

import argparse
import shlex
import sys

from ..runtime.precision import add_dtype_argument
from ..training.experiment import METHODS, ExperimentConfig, run_table2
from .flags import add_flags, from_flags


def add_arguments(p: argparse.ArgumentParser) -> None:
    """ExperimentConfig's flags (core_model/cli/flags.py) and those of the processes."""
    p.add_argument("name", choices=["table2"])
    add_flags(p, ExperimentConfig)
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads, split between the --jobs processes")
    p.add_argument("--jobs", type=int, default=1,
                   help="domains fine-tuned side by side, one process each (2 on two cores)")
    add_dtype_argument(p)
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    cfg = from_flags(ExperimentConfig, args, precision=args.dtype)
    unknown = [m for m in cfg.methods if m not in METHODS]
    if unknown:
        raise SystemExit(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    if isinstance(cfg.seeds, dict) and set(cfg.seeds) != set(cfg.domains):
        raise SystemExit(f"--seeds names {', '.join(cfg.seeds)}; --domains is "
                         f"{','.join(cfg.domains)}")
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    command = "tdu " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    print(f"wrote {run_table2(cfg, command, not args.no_progress, args.jobs)}")
    return 0
