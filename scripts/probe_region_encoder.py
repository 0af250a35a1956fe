"""How much of the region encoder's kind and colour knowledge survives another camera?

A linear probe (softmax regression) on the frozen encoder's features of the annotated object
boxes of a training split, tested on other folders' splits: the clean test scenes and the same
scenes through `tdu data perturb --kind camera` (core_model/data/camera.py).

    tdu data perturb /tmp/ev/tab --kind camera --out /tmp/ev/tab-camera
    python scripts/probe_region_encoder.py --checkpoint core_model/demo_model \
        --train data/demo/tabletop --test /tmp/ev/tab /tmp/ev/tab-camera

A linear probe asks what the features hold, not what some head was trained to say; the same
probe on every test folder keeps the comparison about the pixels alone.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from core_model import Scorer
from core_model.data.scene import crop_regions, load_image


def object_features(scorer: Scorer, root: Path, split: str, limit: int | None
                    ) -> tuple[np.ndarray, list[str], list[str]]:
    """[M, D] encoder features of every annotated object box, with its kind and colour."""
    lines = (root / f"en.{split}.jsonl").read_text().splitlines()[:limit]
    features, kinds, colours = [], [], []
    for line in lines:
        record = json.loads(line)
        objects = [o for o in record["objects"] if o.get("kind")]
        if not objects:
            continue
        image = load_image(root / "image_file" / record["image_file"])
        boxes = np.array([[o["bbox"]["x"], o["bbox"]["y"], o["bbox"]["x"] + o["bbox"]["width"],
                           o["bbox"]["y"] + o["bbox"]["height"]] for o in objects], np.float32)
        crops = torch.from_numpy(crop_regions(image, boxes, scorer.config.crop_size))
        with torch.inference_mode():
            features.append(scorer.model.region_encoder(crops).float().numpy())
        kinds += [o["kind"] for o in objects]
        colours += [(o.get("attributes") or {}).get("colour", "none") for o in objects]
    return np.concatenate(features), kinds, colours


def fit_probe(x: np.ndarray, labels: list[str], steps: int = 300
              ) -> tuple[torch.nn.Linear, list[str], np.ndarray, np.ndarray]:
    """Softmax regression with L2 (full-batch L-BFGS) on standardised features."""
    names = sorted(set(labels))
    y = torch.tensor([names.index(v) for v in labels])
    mean, std = x.mean(0), x.std(0) + 1e-6
    inputs = torch.from_numpy((x - mean) / std)
    probe = torch.nn.Linear(x.shape[1], len(names))
    optimizer = torch.optim.LBFGS(probe.parameters(), max_iter=steps,
                                  line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        optimizer.zero_grad()
        loss = (torch.nn.functional.cross_entropy(probe(inputs), y)
                + 1e-3 * probe.weight.square().sum())
        loss.backward()
        return loss

    optimizer.step(closure)
    return probe, names, mean, std


def accuracy(probe: torch.nn.Linear, names: list[str], mean: np.ndarray, std: np.ndarray,
             x: np.ndarray, labels: list[str]) -> float:
    with torch.no_grad():
        predicted = probe(torch.from_numpy((x - mean) / std)).argmax(1).numpy()
    return float(np.mean([names[k] == v for k, v in zip(predicted, labels, strict=True)]))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None, help="default: the shipped demo model")
    p.add_argument("--train", required=True, help="folder whose train split fits the probe")
    p.add_argument("--test", nargs="+", required=True, help="folders whose test split it scores")
    p.add_argument("--train-images", type=int, default=300)
    args = p.parse_args()
    scorer = Scorer.from_checkpoint(args.checkpoint) if args.checkpoint else Scorer.default()
    x, kinds, colours = object_features(scorer, Path(args.train), "train", args.train_images)
    probes = {"kind": (fit_probe(x, kinds), kinds), "colour": (fit_probe(x, colours), colours)}
    rows = [(f"{args.train} (train split: fitted on)", x, kinds, colours)]
    for folder in args.test:
        rows.append((folder, *object_features(scorer, Path(folder), "test", None)))
    print("| folder | objects | kind [%] | colour [%] |\n|---|---|---|---|")
    for folder, fx, fk, fc in rows:
        kind = 100 * accuracy(*probes["kind"][0], fx, fk)
        colour = 100 * accuracy(*probes["colour"][0], fx, fc)
        print(f"| {folder} | {len(fk)} | {kind:.1f} | {colour:.1f} |")

if __name__ == "__main__":
    main()
