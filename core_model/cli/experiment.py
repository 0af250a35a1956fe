"""`tdu experiment table2`: every method of Table II on both domains, several seeds."""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from ..runtime.precision import add_dtype_argument
from ..training.experiment import METHODS, ExperimentConfig, run_table2
from .pretrain import parse_mix


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = ExperimentConfig()
    p.add_argument("name", choices=["table2"])
    p.add_argument("--domains", default=",".join(d.domains))
    p.add_argument("--seeds", type=parse_seeds, default=d.seeds,
                   help="seeds per cell, or per domain: tabletop:2,room:5")
    p.add_argument("--config", default=d.config)
    p.add_argument("--methods", default=",".join(d.methods),
                   help=f"subset of {', '.join(METHODS)}")
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--pretrain-steps", type=int, default=d.pretrain_steps)
    p.add_argument("--pretrain-mix",
                   default=",".join(f"{k}:{v:g}" for k, v in d.pretrain_mix.items()),
                   help="pretraining tasks and ratios, as tdu pretrain --mix")
    p.add_argument("--itm-hard-negatives", type=float, default=d.itm_hard_negatives,
                   help="share of ITM negatives from the pair's own image (1 grounds best: "
                        "docs/experiment-log.md, H9)")
    p.add_argument("--ot-weight", type=float, default=d.ot_weight)
    p.add_argument("--detector-steps", type=int, default=d.detector_steps)
    p.add_argument("--domain-detector-steps", type=int, default=d.domain_detector_steps)
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--augment-detector", action="store_true",
                   help="train both detectors with random flip, shift, scale and brightness "
                        "of the crops (tdu pretrain --augment)")
    p.add_argument("--data-root", type=Path, default=d.data_root)
    p.add_argument("--out", type=Path, default=d.out)
    p.add_argument("--report", type=Path, default=d.report)
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads, split between the --jobs processes")
    p.add_argument("--jobs", type=int, default=1,
                   help="domains fine-tuned side by side, one process each (2 on two cores)")
    add_dtype_argument(p)
    p.add_argument("--no-progress", action="store_true")


def parse_seeds(text: str) -> int | dict[str, int]:
    try:
        if ":" not in text:
            return int(text)
        return {d: int(n) for d, _, n in (part.partition(":") for part in text.split(","))}
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--seeds wants a count or domain:count pairs (tabletop:2,room:5), got {text!r}"
        ) from None


def run(args: argparse.Namespace) -> int:
    methods = tuple(args.methods.split(","))
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise SystemExit(f"unknown method(s) {unknown}; choose from {', '.join(METHODS)}")
    domains = tuple(args.domains.split(","))
    if isinstance(args.seeds, dict) and set(args.seeds) != set(domains):
        raise SystemExit(f"--seeds names {', '.join(args.seeds)}; --domains is {args.domains}")
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    cfg = replace(ExperimentConfig(), domains=domains, seeds=args.seeds,
                  config=args.config, methods=methods, steps=args.steps,
                  batch_size=args.batch_size, lr=args.lr, pretrain_steps=args.pretrain_steps,
                  pretrain_mix=parse_mix(args.pretrain_mix),
                  itm_hard_negatives=args.itm_hard_negatives, ot_weight=args.ot_weight,
                  detector_steps=args.detector_steps,
                  domain_detector_steps=args.domain_detector_steps, eval_every=args.eval_every,
                  augment_detector=args.augment_detector, precision=args.dtype,
                  data_root=args.data_root, out=args.out, report=args.report)
    command = "tdu " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    print(f"wrote {run_table2(cfg, command, not args.no_progress, args.jobs)}")
    return 0
