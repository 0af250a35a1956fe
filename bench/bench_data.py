"""Data-loader throughput: building the MLU-FI dataset and collating training batches, set
against the training step it has to keep fed.

    python bench/bench_data.py --data data/bench-tabletop [--images 60]

Generates the folder with `tdu synth` if it does not exist.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from core_model import InstructionTokenizer, make_config
from core_model.architectures import build_model
from core_model.dataset import MLUFIDataset, training_order
from core_model.train import TrainConfig, make_optimizer


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, default=Path("data/bench-tabletop"))
    p.add_argument("--images", type=int, default=60)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--batches", type=int, default=200)
    args = p.parse_args()
    if not (args.data / "synth.json").is_file():
        from core_model.synth import generate
        generate("tabletop", args.data, args.images, seed=0, progress=False)
    cfg = make_config("demo")
    tok = InstructionTokenizer()
    t = time.perf_counter()
    ds = MLUFIDataset(args.data, "train", cfg, tok, size=None, progress=False)
    build = time.perf_counter() - t
    order = training_order(ds, args.batch_size, epoch=0, seed=0)
    t = time.perf_counter()
    for i in range(args.batches):
        ds.collate(order[i % len(order)])
    collate = (time.perf_counter() - t) / args.batches
    model = build_model(cfg)
    opt = make_optimizer(model, TrainConfig(lr=1e-4))
    steps = []
    for i in range(12):
        batch = ds.collate(order[i % len(order)])
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = model(batch).loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        steps.append(time.perf_counter() - t)
    step = sorted(steps[2:])[len(steps[2:]) // 2]
    regions = sum(len(r.boxes) for r in ds.regions.values()) / len(ds.regions)
    print(f"dataset: {len(ds)} samples from {len(ds.regions)} images ({regions:.1f} regions "
          f"each) built in {build:.2f} s ({len(ds) / build:,.0f} samples/s)")
    print(f"collate: {1000 * collate:.2f} ms per batch of {args.batch_size} = "
          f"{args.batch_size / collate:,.0f} samples/s")
    print(f"train step (demo, bf16 autocast, batch {args.batch_size}): {1000 * step:.0f} ms = "
          f"{args.batch_size / step:,.0f} samples/s; collating is {100 * collate / step:.1f} % "
          f"of a step")


if __name__ == "__main__":
    main()
