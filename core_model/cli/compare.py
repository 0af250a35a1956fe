"""`tdu compare`: two checkpoints' predictions on the same samples, paired (McNemar's test),
overall and per instruction kind: whether an ablation's difference is more than test-set luck.
Given two top-1 files (`tdu eval --top1-out`), the same on the same (image, instruction)
scenes, per candidate set."""

from __future__ import annotations

import argparse
import json

from ..scoring.compare import format_comparison, paired_comparison
from ..scoring.predictions import read_predictions
from ..scoring.referring import SET_NAMES, is_top1_file, paired_top1, read_scenes


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", help="predictions JSON lines of model A (written by `tdu eval`), or "
                   "its top-1 JSON lines (`tdu eval --top1-out`)")
    p.add_argument("b", help="the same kind of file of model B, on the same samples")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")


def run(args: argparse.Namespace) -> int:
    top1 = is_top1_file(args.a), is_top1_file(args.b)
    if top1[0] != top1[1]:
        raise ValueError(f"{args.a if top1[0] else args.b} holds top-1 records and the other "
                         f"file predictions: give two of the same kind")
    if top1[0]:
        return run_top1(args)
    groups = paired_comparison(read_predictions(args.a), read_predictions(args.b))
    if args.json:
        print(json.dumps(groups, indent=2))
    else:
        print(f"A: {args.a}\nB: {args.b}")
        print(format_comparison(groups))
    return 0


def run_top1(args: argparse.Namespace) -> int:
    sets = paired_top1(read_scenes(args.a), read_scenes(args.b))
    if args.json:
        print(json.dumps(sets, indent=2))
        return 0
    print(f"A: {args.a}\nB: {args.b}")
    for name, groups in sets.items():
        print(f"top-1 on the {SET_NAMES[name]}:")
        print(format_comparison(groups))
    return 0
