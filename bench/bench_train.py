"""Training throughput: `tdu train`'s step against a hand-written fused fp32 AdamW step.

    python bench/bench_train.py [--data data/bench-train] [--threads 1] [--rounds 3]
    python bench/bench_train.py --profile   # cProfile of tdu train's step loop, demo config

In one process, variants interleaved round by round, each with its own copy of the same
random-weight model and its own optimizer:
  reference    the full model forward (every token through the last layer:
               `model(batch, output_hidden=True)`), cross-entropy, backward,
               `torch.optim.AdamW(fused=True)` step, fp32, batches as `training_order` cut them
               before bucketing
  tdu train    `core_model.training.step.train_step` with `TrainConfig()`'s defaults: --dtype auto,
               gradient clipping, bucketed batches (bucket_pool 16)
  no buckets   the same step on the reference's batches
  bf16         the same with bf16 autocast, only where the CPU has native bf16
Configs: `paper` at batch 8 on random 2048-d precomputed features, and `demo` at batch 64 on
the frozen region encoder's cached features (tdu train --freeze-region-encoder). Collating is
timed with the step, as the training loop runs it. Generates a small tabletop folder (seed 0)
if --data does not exist; the features are written beside it.
"""

from __future__ import annotations

import argparse
import copy
import cProfile
import os
import pstats
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from core_model import InstructionTokenizer, make_config
from core_model.data.dataset import MLUFIDataset, detect_regions, training_order
from core_model.data.npz_features import feature_path, write_region_features
from core_model.data.pfnpic import load_split
from core_model.model.architectures import build_model
from core_model.runtime.precision import autocast, cpu_info, dtype_label, resolve_dtype
from core_model.training.optimizer import learning_rate, make_optimizer
from core_model.training.step import set_region_encoder_frozen, train_mode, train_step
from core_model.training.train_config import TrainConfig


def make_data(root: Path, images: int) -> Path:
    """A tabletop folder and, beside it, random 2048-d features on the simulated detections."""
    if not (root / "synth.json").is_file():
        from core_model.data.synth import generate
        generate("tabletop", root, images, seed=0, progress=False)
    features = root.with_name(root.name + "-features")
    if not features.is_dir():
        rng = np.random.default_rng(0)
        for record in load_split(root, "train").records:
            boxes, conf, _ = detect_regions(record)
            write_region_features(feature_path(features, record.image_file), boxes,
                                  rng.normal(size=(len(boxes), 2048)), conf, record.width,
                                  record.height)
    return features


def padding(batches: list[list[int]], ds: MLUFIDataset) -> float:
    """Share of the sequence slots (T + 1 + N per sample) that are padding."""
    used = total = 0
    for b in batches:
        text = [len(ds.token_ids[i]) for i in b]
        regions = [len(ds.context_slots[ds.samples[i].image_file]) for i in b]
        used += sum(text) + sum(regions) + len(b)
        total += len(b) * (max(text) + max(regions) + 1)
    return 1 - used / total


class Variant:
    """One row: a model copy, its optimizer, its batches and how it steps."""

    def __init__(self, name: str, model, ds: MLUFIDataset, batches: list[list[int]],
                 cfg: TrainConfig, reference: bool, precision: str = "auto"):
        self.name, self.model, self.ds, self.batches, self.cfg = name, model, ds, batches, cfg
        self.reference = reference
        self.amp = autocast(precision)
        self.dtype = "float32" if reference else dtype_label(resolve_dtype(precision))
        trainable = [p for p in model.parameters() if p.requires_grad]
        self.optimizer = (torch.optim.AdamW(trainable, lr=cfg.lr, fused=True) if reference
                          else make_optimizer(model, cfg))
        self.step, self.seconds, self.samples = 0, 0.0, 0
        train_mode(model, cfg.freeze_region_encoder)

    def run(self, steps: int, timed: bool = True) -> None:
        start = time.perf_counter()
        for _ in range(steps):
            indices = self.batches[self.step % len(self.batches)]
            batch = self.ds.collate(indices)
            if self.reference:
                out = self.model(batch, output_hidden=True)
                loss = F.cross_entropy(out.logits, batch.labels)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
            else:
                train_step(self.model, self.optimizer, batch, learning_rate(self.step, self.cfg),
                           self.cfg, self.amp)
            self.step += 1
            self.samples += len(indices) if timed else 0
        self.seconds += time.perf_counter() - start if timed else 0.0


def variants(config: str, data: Path, features: Path, batch_size: int,
             tokenizer: InstructionTokenizer) -> list[Variant]:
    model_config = make_config(config)
    frozen = model_config.region_features == "cnn"
    ds = MLUFIDataset(data, "train", model_config, tokenizer, size=None, progress=False,
                      features_dir=None if frozen else features)
    torch.manual_seed(0)
    model = build_model(model_config)
    cfg = TrainConfig(batch_size=batch_size, freeze_region_encoder=frozen)
    set_region_encoder_frozen(model, frozen)
    if frozen:
        ds.encode_regions(model.region_encoder)
    plain = training_order(ds, batch_size, 0, cfg.seed, cfg.per_image)
    bucketed = training_order(ds, batch_size, 0, cfg.seed, cfg.per_image, cfg.bucket_pool)
    rows = [Variant("reference: full forward, fused AdamW, fp32", copy.deepcopy(model), ds,
                    plain, cfg, reference=True),
            Variant("tdu train step (--dtype auto, bucketed)", copy.deepcopy(model), ds,
                    bucketed, cfg, reference=False),
            Variant("tdu train step, no bucketing", copy.deepcopy(model), ds, plain, cfg,
                    reference=False)]
    if cpu_info().native_bf16:
        rows.append(Variant("tdu train step, bf16 autocast, bucketed", copy.deepcopy(model), ds,
                            bucketed, cfg, reference=False, precision="bfloat16"))
    return rows


def profile(rows: list[Variant], steps: int) -> None:
    row = rows[1]
    row.run(1, timed=False)
    profiler = cProfile.Profile()
    profiler.enable()
    row.run(steps)
    profiler.disable()
    print(f"cProfile of {steps} steps of '{row.name}' ({row.seconds / steps * 1000:.0f} ms "
          f"a step), by own time:")
    pstats.Stats(profiler).sort_stats("tottime").print_stats(18)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, default=Path("data/bench-train"))
    p.add_argument("--images", type=int, default=24)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--paper-steps", type=int, default=4, help="steps per variant and round")
    p.add_argument("--demo-steps", type=int, default=2, help="steps per variant and round")
    p.add_argument("--profile", action="store_true")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    features = make_data(args.data, args.images)
    tokenizer = InstructionTokenizer()
    cpu = cpu_info()
    print(f"cpu {cpu.model}, torch capability {cpu.torch_capability}, native bf16 "
          f"{cpu.native_bf16}; {args.threads} torch threads; torch {torch.__version__}; "
          f"load average {os.getloadavg()[0]:.2f} at start")
    if args.profile:
        profile(variants("demo", args.data, features, 64, tokenizer), steps=5)
        return
    table = []
    for config, batch_size, steps in (("paper", 8, args.paper_steps),
                                      ("demo", 64, args.demo_steps)):
        rows = variants(config, args.data, features, batch_size, tokenizer)
        for row in rows:
            row.run(1, timed=False)  # warm-up
        for _ in range(args.rounds):
            for row in rows:
                row.run(steps)
        reference = rows[0].samples / rows[0].seconds
        for row in rows:
            rate = row.samples / row.seconds
            table.append(f"| {config} | {batch_size} | {row.name} | {row.dtype} | "
                         f"{100 * padding(row.batches, row.ds):.0f} % | {rate:.1f} | "
                         f"{rate / reference:.2f}x |")
    print(f"load average {os.getloadavg()[0]:.2f} at the end; {args.rounds} rounds, "
          f"{args.paper_steps} (paper) / {args.demo_steps} (demo) steps per variant and round\n")
    print("| config | batch | step | dtype | padding | samples/s | vs reference |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(table))


if __name__ == "__main__":
    main()
