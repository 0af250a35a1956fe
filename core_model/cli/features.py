"""`tdu features`: a vision backbone's pooled region features of every image of a data folder,
one .npz per image in the layout `--features` reads (npz_features.py), so that one extraction
serves many trainings of a 'precomputed' model. The regions are the simulated detector's, as
`tdu train` draws them with the same --data-seed; OUT/backbone.json records the backbone."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from ..data.dataset import detect_regions
from ..data.formats import read_split
from ..data.npz_features import feature_path, write_region_features
from ..data.scene import load_image
from ..model.backbone import BACKBONE_HELP, VisionBackbone, describe, same_backbone

RECORD = "backbone.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backbone", required=True, metavar="DIR", help=BACKBONE_HELP)
    p.add_argument("--data", required=True, help="PFN-PIC-layout folder")
    p.add_argument("--out", default=None, help="feature folder (default: DATA/features-NAME)")
    p.add_argument("--splits", default="train,validation,test")
    p.add_argument("--data-seed", type=int, default=0,
                   help="seed of the simulated detector (as tdu train's --data-seed)")
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    import torch
    if args.threads:
        torch.set_num_threads(args.threads)
    backbone = VisionBackbone(args.backbone)
    out = Path(args.out or Path(args.data) / f"features-{backbone.identity['name']}")
    record = {"backbone": backbone.identity, "data": str(args.data),
              "data_seed": args.data_seed}
    if (out / RECORD).is_file():
        there = json.loads((out / RECORD).read_text())
        if not same_backbone(there["backbone"], backbone) or there["data_seed"] != args.data_seed:
            raise ValueError(f"{out} holds features of {describe(there['backbone'])} with data "
                             f"seed {there['data_seed']}; this is {describe(backbone.identity)} "
                             f"with seed {args.data_seed}: choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    (out / RECORD).write_text(json.dumps(record, indent=2))
    records = [r for split in args.splits.split(",") for r in read_split(args.data, split).records]
    written, started = 0, time.perf_counter()
    for r in tqdm(records, desc="features", disable=args.no_progress):
        path = feature_path(out, r.image_file)
        if path.is_file():   # an earlier, interrupted run wrote it
            continue
        boxes, conf, _ = detect_regions(r, args.data_seed)
        features = backbone.region_features(load_image(r.image_path), boxes)
        write_region_features(path, boxes, features, conf, r.width, r.height)
        written += 1
    seconds = time.perf_counter() - started
    print(f"wrote {written} feature files ({len(records) - written} already there) to {out}"
          + (f", {1000 * seconds / written:.0f} ms per image" if written else ""),
          file=sys.stderr)
    print(f"train on them with: tdu train --data {args.data} --config paper --features {out} "
          f"--set feature_dim={backbone.dim} --data-seed {args.data_seed} --out RUN")
    return 0
