"""How long the viewer takes from a new instruction to updated boxes, on the server.

Times InteractivePage.set_instruction (what the debounce timer calls): scoring with attention,
drawing the canvas, JPEG-encoding it and queueing every GUI update (table, word pieces,
attention panel with its heatmap). No browser is connected, so it is the server's share only. Wall time suffers when other jobs
share the CPU; the CPU time of the calling thread does not (with --threads 1 all of torch's work
runs on it), so the table gives both.

    python bench/bench_viewer.py [--repeats 40] [--regions 20] [--threads 2]
    python bench/bench_viewer.py --checkpoints core_model/demo_model runs/new/best --rounds 3

With --checkpoints, trained models side by side on the bundled scene, one round of each after
the other (so load that comes and goes falls on both), instead of the random-weight configs.
"""

from __future__ import annotations

import argparse
import os
import socket
import time

import numpy as np
import torch
import viser

from core_model import InstructionTokenizer, Scene, Scorer, TargetDependentUniter, make_config
from core_model.data.scene import load_image
from viewer.app import InteractivePage, StartScene
from viewer.regions import EXAMPLE_IMAGE, EXAMPLE_REGIONS, load_regions

WORDS = ["grab", "pick up", "move", "bring me", "take"]
OBJECTS = ["the red bottle", "the blue can", "the white box", "the small yellow cup",
           "the tissue box", "the black jar", "the green bag", "the coke can"]
PLACES = ["in the upper left box", "on the right", "next to the can", "in the lower right box",
          "near the bottle"]


def instructions(n: int, seed: int = 0) -> list[str]:
    rng = np.random.default_rng(seed)
    return [f"{rng.choice(WORDS)} {rng.choice(OBJECTS)} {rng.choice(PLACES)}" for _ in range(n)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def time_page(server: viser.ViserServer, scorer: Scorer, scene: Scene, texts: list[str]
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """Per set_instruction: wall ms, thread CPU ms, wall ms inside Scorer.score; and the
    probabilities per text."""
    page = InteractivePage(server.gui, server.scene, scorer, StartScene(scene, "bench", texts))
    scoring: list[float] = []
    score = scorer.score

    def timed_score(*a, **kw):
        t0 = time.perf_counter()
        out = score(*a, **kw)
        scoring.append(1000 * (time.perf_counter() - t0))
        return out

    scorer.score = timed_score
    for text in texts[:3]:                      # warm-up
        page.set_instruction(text)
    scoring.clear()
    times, cpu, probs = [], [], []
    for text in texts:
        t0, c0 = time.perf_counter(), time.thread_time()
        page.set_instruction(text)
        times.append(1000 * (time.perf_counter() - t0))
        cpu.append(1000 * (time.thread_time() - c0))
        probs.append(page.session.result.probs.copy())
    del scorer.score
    return np.array(times), np.array(cpu), np.array(scoring), probs


def report(name: str, times: np.ndarray, cpu: np.ndarray, score: np.ndarray) -> None:
    print(f"| {name} | {np.percentile(times, 50):.1f} | {np.percentile(times, 95):.1f} | "
          f"{np.percentile(score, 50):.1f} | {np.percentile(cpu, 50):.1f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--regions", type=int, default=20)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--checkpoints", nargs="+", default=None,
                    help="trained checkpoints to compare on the bundled scene")
    ap.add_argument("--rounds", type=int, default=3, help="with --checkpoints")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    texts = instructions(args.repeats)
    tokenizer = InstructionTokenizer()
    image = load_image(EXAMPLE_IMAGE)           # the bundled example scene and its regions
    boxes = load_regions(EXAMPLE_REGIONS).boxes
    assert len(boxes) >= args.regions, f"the example has only {len(boxes)} regions"
    boxes = boxes[:args.regions]
    rng = np.random.default_rng(0)
    features = rng.normal(size=(args.regions, 2048)).astype(np.float32)
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, image "
          f"{image.shape[1]}x{image.shape[0]}, {args.regions} regions, {args.repeats} "
          f"instructions, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs\n")
    print("| model | instruction -> updated page, p50 ms | p95 ms | of which scoring, p50 ms | "
          "thread CPU, p50 ms |")
    print("|---|---|---|---|---|")
    try:
        if args.checkpoints:
            compare_checkpoints(server, args.checkpoints, Scene(boxes=boxes, image=image),
                                texts, args.rounds)
            return
        torch.manual_seed(0)
        demo = Scorer(TargetDependentUniter(make_config("demo")), tokenizer)
        scene = Scene(boxes=boxes, image=image)
        times, cpu, scoring, _ = time_page(server, demo, scene, texts)
        report("demo (256/4/2, CNN crops), fp32", times, cpu, scoring)
        torch.manual_seed(0)
        demo = Scorer(TargetDependentUniter(make_config("demo", geometry_bias=True)), tokenizer)
        times, cpu, scoring, _ = time_page(server, demo, scene, texts)
        report("demo with the geometry bias, fp32", times, cpu, scoring)

        torch.manual_seed(0)
        paper_model = TargetDependentUniter(make_config("paper"))
        scene = Scene(boxes=boxes, image=image, features=features)
        results = {}
        for dtype in (torch.float32, torch.bfloat16):
            model = paper_model if dtype == torch.float32 else \
                TargetDependentUniter(make_config("paper"))
            if dtype != torch.float32:
                model.load_state_dict(paper_model.state_dict())
            scorer = Scorer(model, tokenizer, dtype=dtype)
            times, cpu, scoring, probs = time_page(server, scorer, scene, texts)
            results[dtype] = np.stack(probs)
            report(f"paper (768/12/2, 2048-d features), {str(dtype).split('.')[1]}", times,
                   cpu, scoring)
        diff = np.abs(results[torch.float32] - results[torch.bfloat16]).max()
        print(f"\nmax |p(bf16) - p(fp32)| over {args.repeats} instructions x {args.regions} "
              f"regions (random weights): {diff:.4f}; load average at the end "
              f"{os.getloadavg()[0]:.1f}")
    finally:
        server.stop()


def compare_checkpoints(server: viser.ViserServer, checkpoints: list[str], scene: Scene,
                        texts: list[str], rounds: int) -> None:
    """Each checkpoint's page timed in turn, `rounds` times; pooled per checkpoint."""
    scorers = {ck: Scorer.from_checkpoint(ck) for ck in checkpoints}
    pooled = {ck: ([], [], []) for ck in checkpoints}
    for _ in range(rounds):
        for ck, scorer in scorers.items():
            for pool, values in zip(pooled[ck], time_page(server, scorer, scene, texts)[:3],
                                    strict=True):
                pool.append(values)
    for ck, pools in pooled.items():
        report(ck, *(np.concatenate(p) for p in pools))


if __name__ == "__main__":
    main()
