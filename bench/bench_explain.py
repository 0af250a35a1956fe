"""What an explanation costs: `Scorer.explain` of every candidate (relevance and gradient x
input, one forward and one backward pass) against `Scorer.score` with every candidate's
attention, and plain scoring, on the bundled scene's first --regions regions, interleaved.
Issue 23's bar: explain <= 3x the forward with attention.

    python bench/bench_explain.py [--regions 20] [--rounds 15] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from core_model import Scene, Scorer
from core_model.data.scene import load_image
from viewer.regions import EXAMPLE_IMAGE, EXAMPLE_REGIONS, load_regions

sys.path.insert(0, str(Path(__file__).parent))
from bench_scorer import TEXT, cpu_name  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regions", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scorer = Scorer.default()
    boxes = load_regions(EXAMPLE_REGIONS).boxes
    if not 1 <= args.regions <= len(boxes):
        ap.error(f"--regions lies in 1..{len(boxes)} (the bundled scene's regions)")
    prepared = scorer.prepare(Scene(boxes=boxes[:args.regions], image=load_image(EXAMPLE_IMAGE)))
    paths = {"score, every candidate's attention": lambda: scorer.score(prepared, TEXT,
                                                                        attention=True),
             "score": lambda: scorer.score(prepared, TEXT),
             "explain, every candidate": lambda: scorer.explain(prepared, TEXT)}
    times: dict[str, list[float]] = {name: [] for name in paths}
    for fn in paths.values():
        fn()
    for _ in range(args.rounds):
        for name, fn in paths.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    print(f"{cpu_name()}, {torch.get_num_threads()} thread(s), load average "
          f"{os.getloadavg()[0]:.1f}; {args.regions} regions, sequence length "
          f"{len(scorer.encode(TEXT)) + 1 + args.regions}, median of {args.rounds}")
    for name, t in times.items():
        print(f"  {name}: {1e3 * np.median(t):.1f} ms")
    ratio = np.median(times["explain, every candidate"]) / np.median(
        times["score, every candidate's attention"])
    print(f"explain / score with attention: {ratio:.2f}x")


if __name__ == "__main__":
    main()
