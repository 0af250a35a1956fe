"""How often the suggested error category matches the planted cause (or the person's label) of
a checkpoint's failures on generated data; prints the agreement and the confusion table.

    tdu synth --domain tabletop --out /tmp/synth --images 200 --seed 0 --quiet
    tdu train ... --out RUN                                  # or the shipped demo model
    python bench/bench_suggest.py --checkpoint RUN/best --data /tmp/synth --split test
"""

from __future__ import annotations

import argparse
import sys

from core_model.scoring.scorer import Scorer
from recordings.agreement import measure
from recordings.labels import LabelKey, LabelStore
from recordings.source import compute_predictions, load_predictions, open_split, select


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", required=True, help="a `tdu synth` folder (planted causes)")
    p.add_argument("--split", default="test")
    p.add_argument("--predictions", default=None, help="a `tdu eval` file; default: compute")
    p.add_argument("--labels", default=None, help="a label store: labels override planted")
    args = p.parse_args()

    scorer = Scorer.from_checkpoint(args.checkpoint)
    dataset = open_split(scorer, args.data, args.split, size=None, progress=False)
    preds = (load_predictions(args.predictions, dataset) if args.predictions
             else compute_predictions(scorer, dataset, args.checkpoint))
    failures = select(preds, "failures")
    planted = sum(bool((r.get("info") or {}).get("planted")) for r in failures)
    print(f"{args.checkpoint} on {args.data} {args.split}: {len(preds)} samples, "
          f"{len(failures)} failures, {planted} of them with a planted cause")
    labels = LabelStore(args.labels, create=False) if args.labels else None
    result = measure(scorer, dataset, failures, labels=labels,
                     key=lambda r: LabelKey.of(args.data, args.split, r.id, args.checkpoint),
                     progress=sys.stderr.isatty())
    print(result.format())


if __name__ == "__main__":
    main()
