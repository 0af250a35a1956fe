"""Time of a vision backbone's region features on the CPU: a base-size ViT (transformers'
ViTConfig() defaults: 12 layers, hidden 768, patch 16; random weights, timing only), read from a
folder as `--backbone DIR` reads it, on the bundled example scene (640 x 512) and its proposed
regions, fp32.

    python bench/bench_backbone.py --threads 1 --side 640,224

Prints, per input side, ms per image (the feature map) and ms per region (pooling the boxes),
the median of --repeats runs, with the CPU's model name and the load average.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from core_model.data.proposals import propose_regions
from core_model.data.scene import load_image
from core_model.model.backbone import VisionBackbone, pool_boxes

SCENE = Path(__file__).resolve().parents[1] / "viewer" / "assets" / "example_scene.png"


def cpu_name() -> str:
    out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    return next((line.split(":", 1)[1].strip() for line in out.splitlines()
                 if line.startswith("Model name")), "unknown CPU")


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--side", default="640,224", help="longer input sides to time")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    from transformers import ViTConfig, ViTModel
    image = load_image(SCENE)
    boxes = propose_regions(image).boxes
    fractions = torch.from_numpy(np.asarray(boxes, np.float32)
                                 / np.array([image.shape[1], image.shape[0]] * 2, np.float32))
    with tempfile.TemporaryDirectory() as folder:
        torch.manual_seed(0)
        ViTModel(ViTConfig()).save_pretrained(folder)
        print(f"{cpu_name()}, {args.threads} thread(s), load average {os.getloadavg()[0]:.1f}; "
              f"ViTConfig() random weights, fp32; {SCENE.name} {image.shape[1]}x{image.shape[0]}, "
              f"{len(boxes)} proposed regions")
        print("| input side | input px | map cells | ms per image | ms per region |")
        print("|---|---|---|---|---|")
        for side in map(int, args.side.split(",")):
            backbone = VisionBackbone(folder, side=side)
            pixels = backbone.pixels(image)
            with torch.no_grad():
                feature_map = backbone.feature_map(pixels)
                image_ms = median_ms(lambda b=backbone, x=pixels: b.feature_map(x), args.repeats)
                pool_ms = median_ms(lambda m=feature_map: pool_boxes(m, fractions), args.repeats)
            print(f"| {side} | {pixels.shape[2]}x{pixels.shape[1]} | "
                  f"{feature_map.shape[2]}x{feature_map.shape[1]} | {image_ms:.0f} | "
                  f"{pool_ms / len(boxes):.3f} |")


if __name__ == "__main__":
    main()
