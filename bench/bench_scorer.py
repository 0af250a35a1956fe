"""Scene scoring, every path side by side in one process, interleaved: the paper's loop over
candidates, one batch before the shortcuts, the Scorer's default path, attention for one
candidate, dynamic int8; and a matmul of the FFN's shape for this machine's GFLOP/s.

"before the shortcuts" is one batch through the full model (every token of every candidate
through both layers, each sequence projected on its own): `model(batch, output_hidden=True)` on
a batch without the one-scene flag. GFLOP per scene are counted by torch's profiler.

    python bench/bench_scorer.py [--regions 20] [--rounds 7] [--threads 1] [--data SYNTH]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from core_model import InstructionTokenizer, Scene, Scorer, TargetDependentUniter, make_config
from core_model.data.scene import load_image
from core_model.model.batching import scene_batch
from core_model.model.layout import SequenceLayout
from viewer.regions import EXAMPLE_IMAGE, EXAMPLE_REGIONS, load_regions

TEXT = "please grab the small red bottle standing between the two blue cans in the upper left box"


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def paths(scorer: Scorer, scene: Scene, text: str) -> dict:
    """name -> a function that scores the scene once and returns p [N]."""
    model, prepared = scorer.model, scorer.prepare(scene)
    ids = scorer.tokenizer.tokenize(text).ids
    n = len(scene)
    batch = scene_batch(ids, prepared.regions, prepared.region_loc, range(n),
                        regions_encoded=True)
    before = dataclasses.replace(batch, one_scene=False)

    @torch.inference_mode()
    def loop():
        return torch.cat([model(dataclasses.replace(
            scene_batch(ids, prepared.regions, prepared.region_loc, [k], regions_encoded=True),
            one_scene=False), output_hidden=True).probs for k in range(n)])

    @torch.inference_mode()
    def batched_before():
        return model(before, output_hidden=True).probs

    return {"per-candidate loop (paper)": loop,
            "one batch, before the shortcuts": batched_before,
            "Scorer default": lambda: torch.from_numpy(scorer.score(prepared, text).probs),
            "Scorer, attention for one candidate":
                lambda: torch.from_numpy(scorer.score(prepared, text, attention=[0]).probs)}


def gflop(fn) -> float:
    """Matmul GFLOP of one call, as torch's profiler counts them."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU],
                                with_flops=True) as prof:
        fn()
    return sum(e.flops for e in prof.key_averages()) / 1e9


def matmul_gflops(rows: int, hidden: int, inner: int, dtype: torch.dtype, repeats: int = 5
                  ) -> float:
    a, b = torch.randn(rows, hidden, dtype=dtype), torch.randn(hidden, inner, dtype=dtype)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * rows * hidden * inner * repeats / (time.perf_counter() - start) / 1e9


def int8_scorer(scorer: Scorer) -> Scorer:
    """torch's dynamic int8 for the transformer's FFN and attention output layers (the model
    reads the other layers' weights directly, which quantized modules do not expose)."""
    names = {n for n, m in scorer.model.named_modules()
             if n.startswith("layers.") and n.rsplit(".", 1)[-1] in ("ffn_in", "ffn_out", "out")}
    spec = dict.fromkeys(names, torch.ao.quantization.default_dynamic_qconfig)
    model = torch.ao.quantization.quantize_dynamic(copy.deepcopy(scorer.model), spec,
                                                   dtype=torch.qint8)
    return Scorer(model, scorer.tokenizer)


def bench(name: str, scorer: Scorer, scene: Scene, rounds: int) -> None:
    fns = paths(scorer, scene, TEXT)
    int8 = int8_scorer(scorer)
    prepared8 = int8.prepare(scene)
    fns["dynamic int8, Scorer default"] = lambda: torch.from_numpy(int8.score(prepared8,
                                                                              TEXT).probs)
    reference = fns["per-candidate loop (paper)"]()
    flops = {k: gflop(f) for k, f in fns.items()}
    times = {k: [] for k in fns}
    for _ in range(rounds):                       # interleaved: drift hits every path alike
        for k, f in fns.items():
            start = time.perf_counter()
            f()
            times[k].append(1000 * (time.perf_counter() - start))
    base = np.median(times["per-candidate loop (paper)"])
    batched = np.median(times["one batch, before the shortcuts"])
    cfg = scorer.config
    length = SequenceLayout(len(scorer.tokenizer.tokenize(TEXT)), len(scene)).length
    print(f"\n### {name}: N = {len(scene)}, L = {length}\n")
    print("| path | ms per scene (median) | vs loop | vs batch before | GFLOP | GFLOP/s | "
          "max abs dp vs loop |")
    print("|---|---|---|---|---|---|---|")
    for k, f in fns.items():
        ms = np.median(times[k])
        dp = float((f() - reference).abs().max())
        print(f"| {k} | {ms:.1f} | {base / ms:.2f}x | {batched / ms:.2f}x | {flops[k]:.2f} | "
              f"{flops[k] / (ms / 1000):.1f} | {dp:.1e} |")
    rows = len(scene) * length
    print(f"\nmatmul [{rows}x{cfg.hidden_size}] x [{cfg.hidden_size}x{cfg.intermediate_size}]: "
          f"fp32 {matmul_gflops(rows, cfg.hidden_size, cfg.intermediate_size, torch.float32):.1f}"
          f" GFLOP/s, bf16 {matmul_gflops(rows, cfg.hidden_size, cfg.intermediate_size, torch.bfloat16, 2):.1f}"
          f" GFLOP/s")


def int8_agreement(scorer: Scorer, data: Path, limit: int = 30) -> None:
    """How often int8 picks the same best box as fp32, over (image, instruction) scenes."""
    from core_model.data.pfnpic import load_split
    int8 = int8_scorer(scorer)
    same = total = 0
    for record in load_split(data, "test").records[:limit]:
        scene = Scene(boxes=record.gt_boxes, image=load_image(record.image_path))
        a, b = scorer.prepare(scene), int8.prepare(scene)
        for text in [o.instructions[0] for o in record.objects if o.instructions]:
            same += scorer.score(a, text).best == int8.score(b, text).best
            total += 1
    print(f"\nint8 top-1 agreement with fp32 over {total} (image, instruction) scenes of {data}: "
          f"{100 * same / total:.1f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--regions", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--data", type=Path, default=None, help="generated data: int8 agreement")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"{cpu_name()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} thread(s), capability "
          f"{torch.backends.cpu.get_cpu_capability()}, load average {os.getloadavg()[0]:.1f}")
    tokenizer = InstructionTokenizer()
    image = load_image(EXAMPLE_IMAGE)
    boxes = load_regions(EXAMPLE_REGIONS).boxes
    torch.manual_seed(0)
    features = np.random.default_rng(0).normal(size=(len(boxes), 2048)).astype(np.float32)
    paper = Scorer(TargetDependentUniter(make_config("paper")), tokenizer)
    bench("paper config (768/12/2, 2048-d features), random weights, fp32", paper,
          Scene(boxes=boxes[:args.regions], image=image, features=features[:args.regions]),
          args.rounds)
    demo = Scorer.default()
    bench("shipped demo model (256/4/2, CNN crops, geometry bias), bundled scene, fp32", demo,
          Scene(boxes=boxes, image=image), args.rounds)
    if args.data is not None:
        int8_agreement(demo, args.data)
    print(f"\nload average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
