"""`tdu labels`: the paper's Table III from a label store, and exports of its labels."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "Table III from a label store; export the labels"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    summary = sub.add_parser("summary", help="count per error category (Table III)")
    export = sub.add_parser("export", help="the current labels (or every change) as CSV/JSON")
    for s in (summary, export):
        s.add_argument("--labels", required=True, help="the label store (.sqlite)")
        s.add_argument("--dataset", default=None, help="only labels of this data folder")
        s.add_argument("--checkpoint", default=None, help="only labels of this checkpoint")
        s.add_argument("--split", default=None, help="only labels of this split")
    export.add_argument("--format", required=True, choices=("csv", "json"))
    export.add_argument("--history", action="store_true",
                        help="every change, oldest first, instead of the current labels")
    export.add_argument("-o", "--out", default=None, help="file to write (default: stdout)")


def table3(counts: dict[str, int]) -> str:
    """Table III's layout: Error ID, description, count; then the total."""
    from .suggest import DESCRIPTIONS
    width = max(len(d) for d in DESCRIPTIONS.values())
    lines = [f"{'Error ID':8s}  {'Description':{width}s}  #Error"]
    lines += [f"{c:8s}  {DESCRIPTIONS[c]:{width}s}  {n:6d}" for c, n in counts.items()]
    lines.append(f"{'Total':8s}  {'-':{width}s}  {sum(counts.values()):6d}")
    return "\n".join(lines)


def nothing_matches(store, filters: dict[str, str | None]) -> str:
    """Why a filtered summary is empty: a mistyped or missing folder reads as zero errors."""
    labels = store.labels()
    said = []
    for name, value in filters.items():
        if value is None:
            continue
        missing = name != "split" and not Path(value).exists()
        known = sorted({getattr(lab.key, name) for lab in labels})
        said.append(f"--{name} {value}" + (" (no such folder)" if missing else "")
                    + f"; the store has labels of {', '.join(known) if known else 'nothing yet'}")
    return "no labels match " + "; ".join(said)


def run(args: argparse.Namespace) -> int:
    from core_model.model.checkpoint import find_checkpoint

    from .labels import LabelStore, LabelStoreError
    # a run folder names its best/, as when the labels were written; a folder since deleted
    # still names its labels as typed
    found = args.checkpoint and find_checkpoint(args.checkpoint)
    checkpoint = str(found) if found else args.checkpoint
    filters = {"dataset": args.dataset, "checkpoint": checkpoint, "split": args.split}
    try:
        with LabelStore(args.labels, create=False) as store:
            if args.action == "summary":
                counts = store.summary(**filters)
                if not sum(counts.values()) and any(filters.values()):
                    print(f"tdu labels: {nothing_matches(store, filters)}", file=sys.stderr)
                    return 2
                print(table3(counts))
                return 0
            active = {k: v for k, v in filters.items() if v is not None}
            text = store.export(args.format, history=args.history, **active)
    except LabelStoreError as exc:
        print(f"tdu labels: {exc}", file=sys.stderr)
        return 2
    if args.out:
        out = Path(args.out)
        tmp = out.with_name(out.name + ".part")
        tmp.write_text(text)
        tmp.replace(out)
    else:
        sys.stdout.write(text)
    return 0
