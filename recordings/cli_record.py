"""`tdu record`: a Rerun recording of a checkpoint's failures (or all predictions) on a split."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "a Rerun recording of the failures on a split"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, help="checkpoint folder, or a run folder "
                   "(its best/)")
    p.add_argument("--data", required=True, help="the dataset folder `tdu eval` read")
    p.add_argument("--split", default="test", choices=["train", "validation", "test"])
    p.add_argument("--only", default="failures", choices=["failures", "all"],
                   help="failures: FP and FN, as in the paper's error analysis (default)")
    p.add_argument("--predictions", default=None,
                   help="a `tdu eval` predictions file; default: compute them here")
    p.add_argument("--scenes", default=None, metavar="FILE",
                   help="the `tdu eval` top-1 file whose scene logits to draw instead of scoring "
                        "each scene again (default: top1-SPLIT.jsonl beside --predictions, when "
                        "there); a scene whose candidate does not score as it says is rescored")
    p.add_argument("--size", default="paper",
                   help="samples when computing predictions: paper, all or a count (as tdu eval)")
    p.add_argument("--data-seed", type=int, default=None,
                   help="seed of the simulated detector (default: the checkpoint's training one)")
    p.add_argument("--features", default=None, help="folder of per-image .npz region features")
    p.add_argument("--backbone", default=None, metavar="DIR",
                   help="the local vision model a backbone checkpoint was trained on")
    p.add_argument("--labels", default=None,
                   help="label store (.sqlite): show each sample's labelled category and note")
    p.add_argument("--jpeg-quality", type=int, default=80)
    p.add_argument("--max-side", type=int, default=640,
                   help="scale larger images down to this many pixels (boxes stay exact)")
    p.add_argument("--explain", action=argparse.BooleanOptionalAction, default=False,
                   help="add each failure's relevance and occlusion (why its candidate got its "
                        "p, cited by the suggestion); off by default: it makes a failure about "
                        "3x slower to record (docs/benchmarks.md)")
    p.add_argument("-o", "--out", required=True, help="the .rrd file to write")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from core_model.data.dataset import DataConfigError
    from core_model.data.scene import SceneError
    from core_model.model.backbone import BackboneError
    from core_model.model.checkpoint import CheckpointError, resolve_checkpoint
    from core_model.model.tokenizer import TokenizerError
    from core_model.scoring.scorer import Scorer

    from .labels import LabelKey, LabelStore, LabelStoreError
    from .record import Budget, write_recording
    from .source import (
        SourceError,
        cases,
        compute_predictions,
        load_predictions,
        open_split,
        scene_logits,
        select,
    )

    out = Path(args.out)
    if out.suffix != ".rrd":
        print(f"tdu record: the output must be a .rrd file, not {out}", file=sys.stderr)
        return 2
    try:
        budget = Budget(args.jpeg_quality, args.max_side)
    except ValueError as exc:
        print(f"tdu record: {exc}", file=sys.stderr)
        return 2
    try:
        labels = LabelStore(args.labels, create=False) if args.labels else None
        checkpoint = resolve_checkpoint(args.checkpoint)   # RUN and RUN/best share label keys
        scorer = Scorer.from_checkpoint(checkpoint, backbone=args.backbone)
        size = None if args.predictions or args.size == "all" else args.size
        dataset = open_split(scorer, args.data, args.split, size=size, data_seed=args.data_seed,
                             features=args.features, progress=not args.quiet)
        predictions = (load_predictions(args.predictions, dataset) if args.predictions
                       else compute_predictions(scorer, dataset, checkpoint))
        chosen = select(predictions, args.only)
        scenes = scenes_file(args)
        scored = scene_logits(scenes, args.split) if scenes is not None else None
        summary = write_recording(
            out, scorer, cases(dataset, chosen), total=len(chosen), labels=labels,
            key=lambda r: LabelKey.of(args.data, args.split, r.id, checkpoint),
            budget=budget, name=f"{checkpoint.name} {args.split} {args.only}",
            properties={"checkpoint": checkpoint.resolve(),
                        "data": Path(args.data).resolve(), "split": args.split,
                        "only": args.only}, explain=args.explain, progress=not args.quiet,
            scored=scored)
    except (CheckpointError, DataConfigError, SceneError, SourceError, LabelStoreError,
            TokenizerError, BackboneError, OSError) as exc:
        print(f"tdu record: {exc}", file=sys.stderr)
        return 2
    failures = sum(r.is_failure for r in predictions)
    print(f"recorded {summary.samples} of {len(predictions)} predictions ({failures} failures) "
          f"to {out}: {summary.bytes / 1e6:.2f} MB, {summary.kb_per_sample:.0f} KB per sample, "
          f"{summary.samples / max(summary.seconds, 1e-9):.1f} samples/s")
    if scored is not None:
        print(f"scene scores of {summary.reused} (image, instruction) pairs taken from "
              f"{scenes}", file=sys.stderr)
    if summary.mismatched:
        print(f"warning: for {len(summary.mismatched)} samples (e.g. {summary.mismatched[0]}) "
              f"the scene's p differs from the predictions file's: was it made by another "
              f"checkpoint?", file=sys.stderr)
    print(f"browse it:  rerun {out}\n"
          f"or in a browser on this machine:  rerun --serve-web --bind 127.0.0.1 "
          f"--web-viewer-port 9090 --port 9876 {out}\n"
          f"  then open http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy")
    return 0


def scenes_file(args: argparse.Namespace) -> Path | None:
    """--scenes, or `tdu eval`'s default top-1 file beside --predictions when it exists."""
    if args.scenes:
        return Path(args.scenes)
    if args.predictions:
        beside = Path(args.predictions).with_name(f"top1-{args.split}.jsonl")
        return beside if beside.is_file() else None
    return None
