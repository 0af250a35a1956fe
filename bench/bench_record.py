"""Recording speed (samples/s) and size (KB per sample) of `tdu record` for the demo model.

Uses the shipped demo checkpoint when there is one, else the demo config with random weights
(the sizes are the same: they depend on the image, the regions and the instruction, not on the
weights). Records --samples predictions spread over the split's images (`--only all`), then
the same samples at other JPEG qualities and image sizes, the budget's levers.

    tdu synth --domain tabletop --out /tmp/bench-synth --images 24 --seed 0 \
        --split-fractions 0,0,1 --quiet
    python bench/bench_record.py --data /tmp/bench-synth --samples 60
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from core_model.model.checkpoint import save_checkpoint
from core_model.model.config import make_config
from core_model.model.paths import BUNDLED_DEMO
from core_model.model.tokenizer import InstructionTokenizer
from core_model.scoring.scorer import Scorer
from recordings.record import Budget, write_recording
from recordings.source import cases, compute_predictions, open_split


def demo_checkpoint(folder: Path) -> tuple[Path, str]:
    if (BUNDLED_DEMO / "config.json").is_file():
        return BUNDLED_DEMO, "shipped demo checkpoint"
    from core_model.model.architectures import build_model
    torch.manual_seed(0)
    save_checkpoint(folder, build_model(make_config("demo")), InstructionTokenizer())
    return folder, "demo config, random weights (no shipped demo checkpoint yet)"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="a dataset folder (e.g. from tdu synth)")
    p.add_argument("--split", default="test")
    p.add_argument("--checkpoint", default=None, help="default: the demo model")
    p.add_argument("--samples", type=int, default=60)
    args = p.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ckpt, which = ((Path(args.checkpoint), args.checkpoint) if args.checkpoint
                       else demo_checkpoint(tmp / "demo"))
        scorer = Scorer.from_checkpoint(ckpt)
        dataset = open_split(scorer, args.data, args.split, size=None, progress=False)
        every = compute_predictions(scorer, dataset, ckpt)
        # spread over the images: one image's steps in a row share most of their JPEG bytes
        # after Rerun's chunk compression, which would flatter the size
        pick = np.unique(np.linspace(0, len(every) - 1, min(args.samples, len(every))).round())
        preds = [every[int(i)] for i in pick]
        regions = [len(dataset.regions[r.image_file].boxes) for r in preds]
        pieces = [len(scorer.tokenizer.tokenize(r.instruction, scorer.config.max_text_len))
                  for r in preds]
        print(f"model: {which}; torch threads {torch.get_num_threads()}")
        images = len({r.image_file for r in preds})
        print(f"{len(preds)} samples of {args.data} {args.split}: {images} images, "
              f"{sum(regions) / len(regions):.1f} regions and "
              f"{sum(pieces) / len(pieces):.1f} word pieces per sample")

        def record(budget: Budget, name: str):
            return write_recording(tmp / name, scorer, cases(dataset, preds), total=len(preds),
                                   budget=budget, progress=False)

        start = time.perf_counter()
        main_run = record(Budget(), "default.rrd")
        wall = time.perf_counter() - start
        print(f"default budget (JPEG q{Budget().jpeg_quality}, max side "
              f"{Budget().max_side}): {main_run.samples / wall:.2f} samples/s, "
              f"{main_run.kb_per_sample:.1f} KB per sample ({main_run.bytes / 1e6:.2f} MB)")
        print("| JPEG quality | max side | KB per sample |")
        print("|---|---|---|")
        for quality, side in ((60, 640), (80, 640), (95, 640), (80, 480), (80, 320)):
            run = record(Budget(quality, side), f"q{quality}-{side}.rrd")
            print(f"| {quality} | {side} | {run.kb_per_sample:.1f} |")


if __name__ == "__main__":
    main()
