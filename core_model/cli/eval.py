"""`tdu eval`: accuracy, the Table IV confusion matrix, accuracy by instruction kind, one JSON
line per sample for the viewer and recordings, and the top-1 (referring) metric with one JSON
line per (image, instruction) for `tdu compare` (`--no-top1` skips it: the paper's metric
alone, as it was printed before)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..data.dataset import split_for_checkpoint
from ..data.spelling import LEXICON_FILE, SpellingFix
from ..model.backbone import BACKBONE_HELP, open_backbone
from ..model.checkpoint import load_checkpoint, resolve_checkpoint, temperature_of
from ..model.paths import BUNDLED_DEMO
from ..scoring.evaluate import (
    accuracy_by_candidate,
    accuracy_by_kind,
    confusion,
    format_report,
    predict,
)
from ..scoring.predictions import predictions_of, write_predictions
from ..scoring.referring import format_summary, score_scenes, summarize, write_scenes
from ..scoring.scorer import Scorer


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, help="checkpoint folder, or a run folder "
                   "(its best/)")
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="test", choices=["train", "validation", "test"])
    p.add_argument("--size", default="paper", help="samples: paper, all or a count")
    p.add_argument("--data-seed", type=int, default=None,
                   help="seed of the simulated detector (default: the checkpoint's training one)")
    p.add_argument("--features", default=None, help="folder of per-image .npz region features")
    p.add_argument("--backbone", default=None, metavar="DIR", help=BACKBONE_HELP)
    p.add_argument("--predictions", default=None,
                   help="where to write the per-sample JSON lines (default: "
                        "CHECKPOINT/predictions-SPLIT.jsonl; for the shipped demo model, "
                        "./predictions-SPLIT.jsonl, so the package folder stays as installed)")
    p.add_argument("--no-top1", action="store_true",
                   help="skip the top-1 metric (is the best box over all candidates the "
                        "target?): it scores every region of each (image, instruction), about "
                        "N/2 times the paper's metric's work for N regions an image")
    p.add_argument("--no-boxes", action="store_true",
                   help="top-1 over the detector's regions only, not also over the annotated "
                        "boxes (about a quarter less work on generated tabletop scenes)")
    p.add_argument("--top1-out", default=None, metavar="FILE",
                   help="where to write the top-1 JSON lines, one per (image, instruction), "
                        "for `tdu compare` (default: top1-SPLIT.jsonl next to the predictions)")
    p.add_argument("--no-spelling", action="store_true",
                   help="read the instructions as written, without mending typos by the "
                        "checkpoint's lexicon.json")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")


def run(args: argparse.Namespace) -> int:
    checkpoint = resolve_checkpoint(args.checkpoint)   # it names the predictions and their file
    backbone = open_backbone(args.backbone)
    model, tokenizer, meta = load_checkpoint(checkpoint, backbone=backbone)
    spelling = (None if args.no_spelling
                else SpellingFix.of_checkpoint(checkpoint, tokenizer.whole_words()))
    dataset = split_for_checkpoint(args.data, args.split, model.config, tokenizer, meta,
                                   size=None if args.size == "all" else args.size,
                                   data_seed=args.data_seed, features=args.features,
                                   backbone=backbone, spelling=spelling)
    temperature = temperature_of(meta)   # 1 unless `tdu calibrate` fitted one
    probs = predict(model, dataset, temperature=temperature)
    labels = np.array([s.label for s in dataset.samples])
    metrics = confusion(labels, probs > 0.5)
    by_kind = accuracy_by_kind(dataset.samples, probs)
    by_candidate = accuracy_by_candidate(dataset.samples, probs, dataset.records)
    path = Path(args.predictions or default_predictions_path(checkpoint, args.split))
    write_predictions(path, predictions_of(dataset.samples, probs, args.split, str(checkpoint)))
    top1 = top1_path = None
    if not args.no_top1:
        scenes = score_scenes(Scorer(model, tokenizer, meta=meta, spelling=spelling), dataset,
                              split=args.split,
                              checkpoint=str(checkpoint), boxes=not args.no_boxes)
        top1 = summarize(scenes)
        top1_path = Path(args.top1_out or path.with_name(f"top1-{args.split}.jsonl"))
        write_scenes(top1_path, scenes)
    if args.json:
        out = {"metrics": metrics, "by_kind": by_kind, "by_candidate": by_candidate,
               "temperature": temperature, "predictions": str(path),
               "spelling": None if spelling is None else {"mended": dataset.mended}}
        if top1 is not None:
            out.update(top1=top1, top1_records=str(top1_path))
        print(json.dumps(out, indent=2))
    else:
        if spelling is not None:
            print(f"spelling: {dataset.mended} distinct instructions mended by "
                  f"{checkpoint / LEXICON_FILE} (--no-spelling reads them as written)")
        print(format_report(metrics, by_kind, by_candidate))
        if top1 is not None:
            print(format_summary(top1))
        if "temperature" in meta:
            print(f"p calibrated with temperature {temperature:.4g} (tdu calibrate)")
        print(f"predictions: {path}")
        if top1_path is not None:
            print(f"top-1 records: {top1_path}")
    return 0


def default_predictions_path(checkpoint: Path, split: str) -> Path:
    """Next to the checkpoint, except the shipped one: the installed package is not a run
    folder, and may not be writable."""
    folder = Path.cwd() if checkpoint.resolve() == BUNDLED_DEMO.resolve() else checkpoint
    return folder / f"predictions-{split}.jsonl"
