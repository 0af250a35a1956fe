"""What an explanation costs: `Scorer.explain` of every candidate (relevance and gradient x
input, one forward and one backward pass) against `Scorer.score` with every candidate's
attention, and plain scoring, on the bundled scene's first --regions regions, interleaved.
Issue 23's bar: explain <= 3x the forward with attention.

Then the interactive page's two new clicks on a viser server (no browser: the server's share,
from the callback to every GUI update queued), on the whole bundled scene and its first example
instruction as the viewer opens: picking "relevance" in Explain by (the explanation of the
selected box computed afresh, the canvas, bars and matrix redrawn) and masking a word in What
if (every candidate rescored). Issue 23's bar: p50 <= 150 ms from a click to the updated page.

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
from viewer.app import InteractivePage, StartScene
from viewer.regions import EXAMPLE_IMAGE, EXAMPLE_REGIONS, load_regions, scene_from_files

sys.path.insert(0, str(Path(__file__).parent))
from bench_scorer import TEXT, cpu_name  # noqa: E402
from bench_viewer import free_port  # noqa: E402


def page_clicks(scorer: Scorer, rounds: int) -> dict[str, list[float]]:
    """Wall and thread-CPU seconds of each click, the viewer's start page on a viser server."""
    import viser
    scene, examples = scene_from_files(None, None)
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    times: dict[str, list[float]] = {f"{c} ({clock})": [] for c in ("explain by relevance",
                                                                    "what if: mask a word")
                                     for clock in ("wall", "CPU")}
    try:
        page = InteractivePage(server.gui, server.scene, scorer,
                               StartScene(scene, "bench", examples))
        words = len(page.session.result.encoding.words)
        for i in range(rounds + 1):
            page.attention.method.value = "attention"
            page.session.explainer.clear()                  # as after a new pick or text
            clicks = {"explain by relevance": lambda: setattr(page.attention.method, "value",
                                                              "relevance"),
                      "what if: mask a word": lambda w=i % words: page.what_if("word", w)}
            for name, click in clicks.items():
                wall, cpu = time.perf_counter(), time.thread_time()
                click()
                if i:                                       # the first round warms up
                    times[f"{name} (wall)"].append(time.perf_counter() - wall)
                    times[f"{name} (CPU)"].append(time.thread_time() - cpu)
        assert page.session.options.method == "relevance" and page.whatif.result.content
    finally:
        server.stop()
    return times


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
    scene = scene_from_files(None, None)[0]
    print(f"viewer clicks, bundled scene ({len(scene)} regions), median and p90 of "
          f"{args.rounds}:")
    for name, t in page_clicks(scorer, args.rounds).items():
        print(f"  {name}: p50 {1e3 * np.median(t):.1f} ms, p90 {1e3 * np.quantile(t, 0.9):.1f} "
              f"ms")


if __name__ == "__main__":
    main()
