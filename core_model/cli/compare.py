"""`tdu compare`: two checkpoints' predictions on the same samples, paired (McNemar's test),
overall and per instruction kind: whether an ablation's difference is more than test-set luck."""

from __future__ import annotations

import argparse
import json

from ..scoring.compare import format_comparison, paired_comparison
from ..scoring.predictions import read_predictions


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", help="predictions JSON lines of model A (written by `tdu eval`)")
    p.add_argument("b", help="predictions JSON lines of model B, on the same samples")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")


def run(args: argparse.Namespace) -> int:
    groups = paired_comparison(read_predictions(args.a), read_predictions(args.b))
    if args.json:
        print(json.dumps(groups, indent=2))
    else:
        print(f"A: {args.a}\nB: {args.b}")
        print(format_comparison(groups))
    return 0
