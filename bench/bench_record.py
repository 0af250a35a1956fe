"""Recording speed (samples/s) and size (KB per sample) of `tdu record` for the demo model.

Uses the shipped demo checkpoint when there is one, else the demo config with random weights
(the sizes are the same: they depend on the image, the regions and the instruction, not on the
weights). Records --samples predictions spread over the split's images (`--only all`), then
the same samples at other JPEG qualities and image sizes, the budget's levers; then the split's
failures (at most --failures) with and without their explanation (relevance and occlusion,
recordings/explained.py), the two interleaved for --rounds rounds so load drifts hit both.

    tdu synth --domain tabletop --out /tmp/bench-synth --images 24 --seed 0 \
        --split-fractions 0,0,1 --quiet
    python bench/bench_record.py --data /tmp/bench-synth --samples 60
    python bench/bench_record.py --data /tmp/bench-synth --samples 0 --failures 30 --rounds 3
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
    p.add_argument("--samples", type=int, default=60, help="0: only the explanation's cost")
    p.add_argument("--failures", type=int, default=30)
    p.add_argument("--rounds", type=int, default=3)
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
        failures = [r for r in every if r.is_failure][:max(0, args.failures)]
        print(f"model: {which}; torch threads {torch.get_num_threads()}")
        for kind, chosen in (("samples", preds), ("failures", failures)):
            if chosen:
                describe(scorer, dataset, chosen, f"{kind} of {args.data} {args.split}")

        def record(budget: Budget, name: str, chosen=preds, explain: bool = False):
            return write_recording(tmp / name, scorer, cases(dataset, chosen), total=len(chosen),
                                   budget=budget, explain=explain, progress=False)

        if args.failures > 0:
            explanation_cost(record, failures, args.rounds)
        if not preds:
            return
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


def describe(scorer: Scorer, dataset, chosen: list, what: str) -> None:
    regions = [len(dataset.regions[r.image_file].boxes) for r in chosen]
    pieces = [len(scorer.tokenizer.tokenize(r.instruction, scorer.config.max_text_len))
              for r in chosen]
    images = len({r.image_file for r in chosen})
    print(f"{len(chosen)} {what}: {images} images, {np.mean(regions):.1f} regions and "
          f"{np.mean(pieces):.1f} word pieces per sample")


def explanation_cost(record, failures: list, rounds: int) -> None:
    """Failures/s with and without each failure's explanation, interleaved (order alternating
    per round); medians of the rounds' recording times."""
    if not failures:
        print("no failures on this split: nothing to explain")
        return
    seconds: dict[bool, list[float]] = {True: [], False: []}
    sizes: dict[bool, float] = {}
    for i in range(rounds):
        for explain in ((True, False) if i % 2 == 0 else (False, True)):
            run = record(Budget(), f"failures-{explain}.rrd", failures, explain)
            seconds[explain].append(run.seconds)
            sizes[explain] = run.kb_per_sample
    median = {k: float(np.median(v)) for k, v in seconds.items()}
    print(f"{len(failures)} failures, {rounds} interleaved rounds (median):")
    print("| explanation | failures/s | ms per failure | KB per failure |")
    print("|---|---|---|---|")
    for explain in (False, True):
        print(f"| {'on (--explain)' if explain else 'off (the default)'} | "
              f"{len(failures) / median[explain]:.2f} | "
              f"{1000 * median[explain] / len(failures):.0f} | {sizes[explain]:.1f} |")
    print(f"explanation cost: {100 * (median[True] / median[False] - 1):+.0f} % of a failure's "
          f"recording time")


if __name__ == "__main__":
    main()
