"""How long tdu-viewer's dataset mode takes to start, to step, and to save a label (server side).

Start: DataSource.open on a generated tabletop test split (the split rebuilt, predictions
computed as `tdu eval` does). Step: DatasetPage.step(1) on the labelling page (score the
sample's scene with attention, suggest, read its label, draw and queue every GUI update), in
p order so that some steps stay on an image and others go to a new one (its crops and picture
are made then).
Save: DatasetPage.save after a choice (LabelStore.save, committed with synchronous=FULL, then
the progress count). No browser is connected. Random weights (timing only); thread CPU is the
calling thread's, which other jobs on the machine do not inflate.

    python bench/bench_dataset_mode.py [--images 6] [--steps 60]
"""

from __future__ import annotations

import argparse
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch
import viser

from core_model import InstructionTokenizer, Scorer, TargetDependentUniter, make_config
from core_model.data.synth import generate
from core_model.model.checkpoint import save_checkpoint
from recordings.labels import LabelStore
from viewer.dataset_mode import DatasetPage
from viewer.labelling import Labeller
from viewer.samples import DataSource


def timed(fn) -> tuple[float, float]:
    """(wall ms, thread CPU ms) of fn()."""
    w, c = time.perf_counter(), time.thread_time()
    fn()
    return 1000 * (time.perf_counter() - w), 1000 * (time.thread_time() - c)


def row(name: str, samples: list[tuple[float, float]]) -> str:
    wall, cpu = np.array(samples).T
    return (f"| {name} | {len(wall)} | {np.percentile(wall, 50):.1f} | "
            f"{np.percentile(wall, 95):.1f} | {np.percentile(cpu, 50):.1f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, default=6)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--with-index", action="store_true",
                        help="step again while the app's SceneIndex scores the split's scenes "
                             "in the background, as tdu-viewer does after it starts")
    args = parser.parse_args()
    torch.set_num_threads(1)
    work = Path(tempfile.mkdtemp(prefix="tdu-bench-dataset-"))
    generate("tabletop", work / "data", images=args.images, seed=1, fractions=(0.0, 0.0, 1.0),
             progress=False)
    torch.manual_seed(0)
    ckpt = save_checkpoint(work / "ckpt", TargetDependentUniter(make_config("demo")),
                           InstructionTokenizer())
    scorer = Scorer.from_checkpoint(ckpt)
    start: list[DataSource] = []
    open_ms = timed(lambda: start.append(DataSource.open(scorer, ckpt, work / "data", "test",
                                                         size=None, progress=False)))
    source = start[0]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    store = LabelStore(work / "labels.sqlite")
    lock = threading.Lock()
    page = DatasetPage(server.gui, server.scene, source, lock, failures=True,
                       labeller=Labeller(store, source.key, "bench"))
    page.set_sort("p ascending")     # mixes the images: steps of both kinds
    same, new, save, busy = [], [], [], []
    for i in range(min(args.steps, len(page.browser.order) - 1)):
        image = page.view.prediction.image_file
        page.choose(("ER", "AE", "OOV", "IVI", "OCE")[i % 5])
        save.append(timed(page.save))
        t = timed(lambda: page.step(1))
        (same if page.view.prediction.image_file == image else new).append(t)
    if args.with_index:
        from viewer.scene_index import SceneIndex  # not in the code before the index
        index = SceneIndex(source, lock)
        page.index = index           # as DatasetApp gives it: a step holds the index
        index.start()
        page.browser.jump(0)
        for _ in range(min(args.steps, len(page.browser.order) - 1)):
            if index.complete:
                break
            busy.append(timed(lambda: page.step(1)))
        index.stop()
    server.stop()
    regions = np.mean([len(r.boxes) for r in source.dataset.regions.values()])
    print(f"{args.images} tabletop images, {len(source.predictions)} test predictions, "
          f"{regions:.0f} regions per image; demo-size model, fp32, 1 torch thread; load "
          f"average {os.getloadavg()[0]:.1f}\n")
    print("| what | n | wall p50 ms | wall p95 ms | thread CPU p50 ms |\n|---|---|---|---|---|")
    print(row("start: rebuild split + compute predictions", [open_ms]))
    print(row("step to a sample of the same image", same))
    if new:
        print(row("step to a sample of a new image", new))
    print(row("save a label (+ progress)", save))
    if busy:
        print(row("step while the SceneIndex runs", busy))


if __name__ == "__main__":
    main()
