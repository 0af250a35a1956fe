"""Data-loader throughput: building the MLU-FI dataset and collating training batches, set
against the training step it has to keep fed.

    python bench/bench_data.py --data data/bench-tabletop [--images 60] [--threads 1]
    python bench/bench_data.py --freeze-region-encoder   # tdu train --freeze-region-encoder

Generates the folder (tabletop, seed 0) if it does not exist; an existing folder is used as it
is, whatever --images says. The training step is `tdu train`'s: demo config, bf16 autocast,
AdamW, gradient clipping; the CNN region encoder is trained on the crops, or with
--freeze-region-encoder computes every region's feature once (timed apart) and steps skip it.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from core_model import InstructionTokenizer, make_config
from core_model.data.dataset import MLUFIDataset, training_order
from core_model.model.architectures import build_model
from core_model.training.optimizer import make_optimizer
from core_model.training.step import set_region_encoder_frozen
from core_model.training.train_config import TrainConfig

WARMUP, TIMED_STEPS = 2, 10


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, default=Path("data/bench-tabletop"))
    p.add_argument("--images", type=int, default=60)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--batches", type=int, default=200, help="batches collated for the timing")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads (default: torch's choice, as tdu train)")
    p.add_argument("--freeze-region-encoder", action="store_true")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if not (args.data / "synth.json").is_file():
        from core_model.data.synth import generate
        generate("tabletop", args.data, args.images, seed=0, progress=False)
    cfg = make_config("demo")
    tok = InstructionTokenizer()
    t = time.perf_counter()
    ds = MLUFIDataset(args.data, "train", cfg, tok, size=None, progress=False)
    build = time.perf_counter() - t
    model = build_model(cfg)
    train_cfg = TrainConfig(lr=1e-4, freeze_region_encoder=args.freeze_region_encoder)
    set_region_encoder_frozen(model, train_cfg.freeze_region_encoder)
    encode = None
    if train_cfg.freeze_region_encoder:
        t = time.perf_counter()
        ds.encode_regions(model.region_encoder)
        encode = time.perf_counter() - t
    order = training_order(ds, args.batch_size, epoch=0, seed=0)
    t = time.perf_counter()
    for i in range(args.batches):
        ds.collate(order[i % len(order)])
    collate = (time.perf_counter() - t) / args.batches
    opt = make_optimizer(model, train_cfg)
    model.train()
    if train_cfg.freeze_region_encoder:
        model.region_encoder.eval()
    steps = []
    for i in range(WARMUP + TIMED_STEPS):
        batch = ds.collate(order[i % len(order)])
        t = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss = model(batch).loss
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), train_cfg.clip)
        opt.step()
        steps.append(time.perf_counter() - t)
    step = sorted(steps[WARMUP:])[TIMED_STEPS // 2]
    regions = sum(len(r.boxes) for r in ds.regions.values()) / len(ds.regions)
    print(f"dataset: {len(ds)} samples from {len(ds.regions)} images ({regions:.1f} regions "
          f"each) built in {build:.2f} s ({len(ds) / build:,.0f} samples/s)")
    if encode is not None:
        print(f"frozen region encoder: features of all {round(regions * len(ds.regions))} "
              f"regions in {encode:.2f} s, once ({regions * len(ds.regions) / encode:,.0f} "
              f"regions/s)")
    print(f"collate: {1000 * collate:.2f} ms per batch of {args.batch_size} = "
          f"{args.batch_size / collate:,.0f} samples/s")
    frozen = ", region encoder frozen" if train_cfg.freeze_region_encoder else ""
    print(f"train step (demo {cfg.hidden_size}/{cfg.num_heads}/{cfg.intermediate_size}, bf16 "
          f"autocast, batch {args.batch_size}{frozen}, {torch.get_num_threads()} torch threads, "
          f"median of {TIMED_STEPS} steps after {WARMUP}): {1000 * step:.0f} ms = "
          f"{args.batch_size / step:,.0f} samples/s; collating is {100 * collate / step:.1f} % "
          f"of a step")


if __name__ == "__main__":
    main()
