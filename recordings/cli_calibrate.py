"""`tdu calibrate`: fit temperature scaling on the validation split (the paper selects by
validation too), store T in the checkpoint, and show ECE and a reliability diagram before and
after on the test split.

It lives here, not in core_model/cli, because it draws (drawing/), which core_model must not
import (docs/architecture.md); it registers through the tdu.commands entry points."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

HELP = "fit temperature scaling on validation; ECE and reliability diagrams on test"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from core_model.model.backbone import BACKBONE_HELP
    p.add_argument("--checkpoint", required=True, help="checkpoint folder, or a run folder "
                   "(its best/); its config.json gains the temperature")
    p.add_argument("--data", required=True)
    p.add_argument("--size", default="paper", help="samples per split: paper, all or a count")
    p.add_argument("--data-seed", type=int, default=None,
                   help="seed of the simulated detector (default: the checkpoint's training one)")
    p.add_argument("--features", default=None, help="folder of per-image .npz region features")
    p.add_argument("--backbone", default=None, metavar="DIR", help=BACKBONE_HELP)
    p.add_argument("--out", default=None, help="folder for the two diagrams (default: the "
                   "checkpoint folder)")
    p.add_argument("--overwrite", action="store_true",
                   help="refit a checkpoint that already has a temperature (refused otherwise)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")


def run(args: argparse.Namespace) -> int:
    from core_model.data.dataset import split_for_checkpoint
    from core_model.model.backbone import open_backbone
    from core_model.model.checkpoint import (
        load_checkpoint,
        read_meta,
        resolve_checkpoint,
        write_temperature,
    )
    from core_model.scoring.calibration import (
        ECE_BINS,
        fit_temperature,
        nll,
        probabilities,
        reliability,
    )
    from core_model.scoring.evaluate import predict_logits
    from drawing.reliability import reliability_diagram

    checkpoint = resolve_checkpoint(args.checkpoint)
    meta = read_meta(checkpoint)
    if "temperature" in meta and not args.overwrite:
        raise ValueError(f"checkpoint {checkpoint} is already calibrated (temperature "
                         f"{meta['temperature']:.4g}); pass --overwrite to fit it again")
    backbone = open_backbone(args.backbone)
    model, tokenizer, meta = load_checkpoint(checkpoint, backbone=backbone)
    size = None if args.size == "all" else args.size
    splits = {split: split_for_checkpoint(args.data, split, model.config, tokenizer, meta,
                                          size=size, data_seed=args.data_seed,
                                          features=args.features, backbone=backbone)
              for split in ("validation", "test")}
    logits = {split: predict_logits(model, ds) for split, ds in splits.items()}
    labels = {split: np.array([s.label for s in ds.samples]) for split, ds in splits.items()}
    # always from the logits as trained: a refit does not stack on the old temperature
    temperature = fit_temperature(logits["validation"], labels["validation"])
    out = Path(args.out) if args.out else checkpoint
    out.mkdir(parents=True, exist_ok=True)
    result = {"temperature": temperature, "bins": ECE_BINS,
              "validation_nll": {"before": nll(logits["validation"], labels["validation"]),
                                 "after": nll(logits["validation"], labels["validation"],
                                              temperature)}}
    for when, t in (("before", 1.0), ("after", temperature)):
        rel = reliability(probabilities(logits["test"], t), labels["test"])
        picture = reliability_diagram(rel.edges, rel.accuracy, rel.counts, rel.ece,
                                      title=f"test, T={t:.3g}")
        path = out / f"reliability-test-{when}.png"
        if not cv2.imwrite(str(path), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR)):
            raise OSError(f"cannot write {path}")
        result[f"test_ece_{when}"] = rel.ece
        result[f"diagram_{when}"] = str(path)
    config = write_temperature(checkpoint, temperature, {
        "method": "temperature scaling, NLL on validation (L-BFGS on log T)",
        "data": str(args.data), "size": args.size, "data_seed": args.data_seed,
        "validation_samples": len(splits["validation"].samples),
        "validation_nll": result["validation_nll"], "ece_bins": ECE_BINS,
        "test_ece": {"before": result["test_ece_before"], "after": result["test_ece_after"]},
        "replaced": meta.get("temperature")})
    result["config"] = str(config)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        if meta.get("temperature") is not None:
            print(f"replaced temperature {meta['temperature']:.4g}")
        print(f"temperature {temperature:.4g} (validation, {len(splits['validation'].samples)} "
              f"pairs: NLL {result['validation_nll']['before']:.4f} -> "
              f"{result['validation_nll']['after']:.4f})")
        print(f"test ECE ({ECE_BINS} equal-width bins of max(p, 1-p), "
              f"{len(splits['test'].samples)} pairs): {result['test_ece_before']:.4f} -> "
              f"{result['test_ece_after']:.4f}; decisions and rankings unchanged")
        print(f"diagrams: {result['diagram_before']}, {result['diagram_after']}")
        print(f"stored in {config}")
    return 0
