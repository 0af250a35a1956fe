"""How fast `tdu synth` draws, and what the output is like.

    python bench/bench_synth.py                      # 1,000 tabletop + 1,000 room images
    python bench/bench_synth.py --write docs/benchmarks.md

For each domain: wall time of `generate` with one process and with two, disk use, and where a
single process spends its time (scene rendering, instruction grammar, PNG encoding) on a sample.
With --write, the markdown section replaces this benchmark's section in that file (or is
appended); other sections are kept.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

import cv2

from core_model.data.synth import generate
from core_model.data.synth.dataset import PNG_FLAGS, _grammar, image_rng

TITLE = "## Synthetic scenes (`tdu synth`)"


def stages(domain: str, images: int) -> dict[str, tuple[float, float]]:
    """Mean (wall, thread CPU) ms per image spent in each stage of one process. Thread CPU
    is the work itself; other jobs on a shared machine inflate only the wall time."""
    from core_model.data.synth import room, tabletop
    render = (tabletop if domain == "tabletop" else room).render
    grammar = _grammar()
    total = {"render": [0.0, 0.0], "grammar": [0.0, 0.0], "png": [0.0, 0.0]}
    render(image_rng(12345, domain, images))                 # warm-up: caches, tiles

    def timed(stage, fn):
        t, c = time.perf_counter(), time.thread_time()
        out = fn()
        total[stage][0] += time.perf_counter() - t
        total[stage][1] += time.thread_time() - c
        return out

    for k in range(images):
        rng = image_rng(12345, domain, k)
        scene = timed("render", lambda rng=rng: render(rng))

        def say(scene=scene, rng=rng):
            anchors = grammar.anchor_names(scene)
            for i in range(len(scene.objects)):
                grammar.instructions(scene, i, rng, anchors)
            grammar.descriptions(scene, rng)

        timed("grammar", say)
        timed("png", lambda scene=scene: cv2.imencode(
            ".png", cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR), PNG_FLAGS))
    return {k: (1000 * w / images, 1000 * c / images) for k, (w, c) in total.items()}


def run(domain: str, images: int, workers: int, seed: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"bench-synth-{domain}-"))
    try:
        t, c = time.perf_counter(), time.process_time()
        s = generate(domain, out, images, seed, workers=workers, overwrite=True, progress=False)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {"domain": domain, "workers": workers, "wall": wall, "ms": 1000 * wall / images,
            "cpu_ms": 1000 * cpu / images if workers == 1 else None,
            "mb": size / 2**20, "objects": s["objects"] / images,
            "instructions": s["instructions"], "needs": s["needs_context_share"],
            "planted": s["planted_share"], "by_cause": s["planted"]}


def section(args, rows: list[dict], split: dict[str, dict[str, float]], load: tuple) -> str:
    cmd = "python bench/bench_synth.py " + " ".join(sys.argv[1:])
    lines = [TITLE, "",
             f"Command: `{cmd.strip()}` ({args.images} images per domain, seed {args.seed}; "
             f"{time.strftime('%Y-%m-%d')}).",
             f"Machine: {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, "
             f"shared with other jobs: load average {load[0]:.1f} before, {load[1]:.1f} after, "
             "so treat the times as upper bounds.", "",
             "| domain | processes | wall (s) | wall ms / image | CPU ms / image | disk (MB) | "
             "objects / image | instructions | needs context | planted |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cpu = "" if r["cpu_ms"] is None else f"{r['cpu_ms']:.0f}"
        lines.append(f"| {r['domain']} | {r['workers']} | {r['wall']:.1f} | {r['ms']:.0f} | "
                     f"{cpu} | "
                     f"{r['mb']:.0f} | {r['objects']:.1f} | {r['instructions']} | "
                     f"{100 * r['needs']:.1f} % | {100 * r['planted']:.1f} % "
                     f"{json.dumps(r['by_cause'])} |")
    lines += ["", "CPU ms / image is the process's own CPU time (one process only): what the work "
              "costs, whatever else the machine runs.", "",
              f"One process, mean ms per image by stage, wall / thread CPU "
              f"({args.stage_images} images):", "",
              "| domain | render | grammar | PNG encode | total |", "|---|---|---|---|---|"]
    for d, v in split.items():
        total = [sum(x[k] for x in v.values()) for k in (0, 1)]
        lines.append(f"| {d} | " + " | ".join(f"{w:.0f} / {c:.0f}" for w, c in
                                                [*v.values(), total]) + " |")
    return "\n".join(lines) + "\n"


def write(path: Path, text: str) -> None:
    old = path.read_text() if path.is_file() else "# Benchmarks\n"
    pattern = re.compile(re.escape(TITLE) + r".*?(?=^## |\Z)", re.S | re.M)
    new = pattern.sub(lambda _: text + "\n", old) if pattern.search(old) else \
        old.rstrip("\n") + "\n\n" + text
    path.write_text(new)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--images", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--domains", nargs="+", default=["tabletop", "room"])
    p.add_argument("--stage-images", type=int, default=50)
    p.add_argument("--write", type=Path, default=None, help="markdown file to update")
    args = p.parse_args()
    before = os.getloadavg()[0]
    rows = [run(d, args.images, w, args.seed) for d in args.domains for w in args.workers]
    split = {d: stages(d, args.stage_images) for d in args.domains}
    text = section(args, rows, split, (before, os.getloadavg()[0]))
    print(text)
    if args.write:
        write(args.write, text)


if __name__ == "__main__":
    main()
