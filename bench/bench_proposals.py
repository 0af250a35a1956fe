"""Recall and speed of the OpenCV proposer, and the simulated detector's statistics.

    python bench/bench_proposals.py                   # real photo + generated tabletop scenes
    python bench/bench_proposals.py --data DIR        # also any PFN-PIC-layout folder
    python bench/bench_proposals.py --fit 5,7,13      # refit the proposer's ranking (as shipped)

Prints recall at IoU >= 0.5 (the share of annotated objects some proposal covers), the
proposer's time per image, and for the simulated detector the share of objects that keep a
positive (IoU > 0.7) and the share of boxes in the 0.3-0.7 band that samples never use.

--fit draws generated tabletop scenes of the given seeds and fits the proposer's ranking on
their candidates: a logistic additive model (one piecewise-linear curve per feature, knots at
the feature's quantiles) that tells boxes with IoU >= 0.5 to some object from the rest. Each
object counts once however many candidates cover it (its candidates share a weight), so small
objects with few candidates are not outvoted by big ones. It prints `RANKING_BIAS` and
`RANKING` to paste into core_model/data/proposals.py. Keep the seeds apart from the ones reported
(--seed, 11 by default) and tested (3, tests/test_proposals.py); the shipped ranking is the
output of `--fit 5,7,13`.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from core_model.data.boxes import iou_matrix
from core_model.data.pfnpic import ImageRecord, load_split
from core_model.data.proposals import (
    FEATURES,
    candidate_features,
    propose_regions,
    recall,
    simulate_detections,
)
from core_model.data.samples import stable_seed
from core_model.data.scene import load_image

ROOT = Path(__file__).resolve().parents[1]
CAPS = (10, 20, 30, 40, 60, 80, 100)
FIT_IMAGES = 20      # scenes per seed for --fit
KNOTS = 5            # per feature curve
POSITIVE_SHARE = 0.1  # total weight of the positives against the negatives' total
L2 = 1.0


def proposer_report(name: str, images: list[tuple[np.ndarray, np.ndarray]], repeat: int) -> None:
    hits: dict = {c: 0 for c in (*CAPS, "all")}
    total, candidates, times, cpu = 0, 0, [], []
    for image, gt in images:
        for _ in range(repeat):
            start, start_cpu = time.perf_counter(), time.process_time()
            det = propose_regions(image, max_regions=max(CAPS))
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        for c in CAPS:
            hits[c] += round(recall(det.boxes[:c], gt) * len(gt))
        # every candidate, before NMS and the cap: what ranking could reach at best
        every = propose_regions(image, max_regions=10**6, nms_iou=1.0)
        hits["all"] += round(recall(every.boxes, gt) * len(gt))
        candidates += len(every)
        total += len(gt)
    side = max(images[0][0].shape[:2])
    print(f"{name}: {len(images)} images, {total} objects, longest side {side} px")
    print("  recall@IoU0.5 with " + ", ".join(f"{c} regions {hits[c] / total:.3f}" for c in CAPS))
    print(f"  all candidates before NMS and the cap: recall {hits['all'] / total:.3f}, "
          f"{candidates / len(images):.0f} boxes per image")
    print(f"  proposer time per image: median {np.median(times) * 1e3:.0f} ms wall, "
          f"min {np.min(times) * 1e3:.0f} ms, median CPU {np.median(cpu) * 1e3:.0f} ms "
          f"({len(times)} runs)")


def simulator_report(name: str, records: list[ImageRecord], seed: int) -> None:
    kept = total = band = boxes = 0
    counts = []
    for r in records:
        det = simulate_detections(r.gt_boxes, r.width, r.height,    # the seeds training uses
                                  seed=stable_seed(seed, "detector", r.image_file))
        iou = iou_matrix(det.boxes, r.gt_boxes)
        if r.objects:
            kept += int((iou.max(axis=0) > 0.7).sum())
            best = iou.max(axis=1)
            band += int(((best >= 0.3) & (best <= 0.7)).sum())
        total += len(r.objects)
        boxes += len(det)
        counts.append(len(det))
    print(f"simulated detector on {name}: {len(records)} images, objects with a box IoU > 0.7: "
          f"{kept / max(total, 1):.3f}, boxes in 0.3-0.7: {band / max(boxes, 1):.3f}, "
          f"boxes per image {min(counts)}-{max(counts)} (mean {np.mean(counts):.1f})")


def fit_ranking(seeds: list[int], images: int) -> None:
    """Fit the proposer's ranking on generated scenes and print it (see the module doc)."""
    from core_model.data.synth import generate
    features, labels, weights = [], [], []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            generate("tabletop", Path(tmp), images=images, seed=seed, progress=False)
            for image, gt in folder_images(Path(tmp), images)[0]:
                boxes, f = candidate_features(image)
                iou = iou_matrix(boxes, gt)
                positive = iou.max(axis=1) >= 0.5
                owner = iou.argmax(axis=1)
                share = np.bincount(owner[positive], minlength=len(gt))
                w = np.ones(len(boxes))
                w[positive] = 1.0 / share[owner[positive]]
                features.append(f)
                labels.append(positive)
                weights.append(w)
    x, y, w = np.concatenate(features), np.concatenate(labels), np.concatenate(weights)
    w[y] *= POSITIVE_SHARE * w[~y].sum() / w[y].sum()
    knots = [np.unique(np.quantile(x[:, j], np.linspace(0, 1, KNOTS))) for j in range(x.shape[1])]
    basis = np.concatenate([hat_basis(x[:, j], k) for j, k in enumerate(knots)]
                           + [np.ones((len(x), 1))], axis=1)
    beta = logistic_fit(basis, y.astype(np.float64), w)
    print(f"# {len(seeds)} seeds x {images} scenes: {len(x)} candidates, {int(y.sum())} "
          f"positive; seeds {','.join(map(str, seeds))}")
    print(f"RANKING_BIAS = {beta[-1]:.4f}")
    print("RANKING: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {")
    start = 0
    for name, k in zip(FEATURES, knots, strict=True):
        values = beta[start:start + len(k)]
        start += len(k)
        print(f'    "{name}": ({fmt(k)}, {fmt(values)}),')
    print("}")


def fmt(values: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in values) + ("," if len(values) == 1 else "") + ")"


def hat_basis(x: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """[N, len(knots)]: column t is the piecewise-linear curve that is 1 at knot t and 0 at the
    others, so a weighted sum of the columns is np.interp(x, knots, weights)."""
    eye = np.eye(len(knots))
    return np.stack([np.interp(x, knots, eye[t]) for t in range(len(knots))], axis=1)


def logistic_fit(x: np.ndarray, y: np.ndarray, w: np.ndarray, iterations: int = 50) -> np.ndarray:
    """Weighted L2-regularised logistic regression by Newton steps (the last column of `x` is
    the unpenalised bias)."""
    beta = np.zeros(x.shape[1])
    penalty = np.full(x.shape[1], L2)
    penalty[-1] = 0.0
    for _ in range(iterations):
        p = 1 / (1 + np.exp(-np.clip(x @ beta, -30, 30)))
        gradient = x.T @ (w * (p - y)) + penalty * beta
        hessian = (x * (w * p * (1 - p))[:, None]).T @ x + np.diag(penalty + 1e-9)
        step = np.linalg.solve(hessian, gradient)
        beta -= step
        if np.abs(step).max() < 1e-6:
            break
    return beta


def folder_images(root: Path, limit: int) -> tuple[list, list[ImageRecord]]:
    records = [r for s in ("train", "validation", "test")
               for r in load_split(root, s).records if r.objects][:limit]
    return [(load_image(r.image_path), r.gt_boxes) for r in records], records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, help="a PFN-PIC-layout folder to measure as well")
    parser.add_argument("--synth-images", type=int, default=20,
                        help="generated tabletop scenes to measure (0: none)")
    parser.add_argument("--limit", type=int, default=50, help="images used from --data")
    parser.add_argument("--repeat", type=int, default=1, help="timed runs per image")
    parser.add_argument("--seed", type=int, default=11, help="generator and detector seed")
    parser.add_argument("--fit", help="comma-separated generator seeds: refit the ranking")
    args = parser.parse_args()
    if args.fit:
        fit_ranking([int(s) for s in args.fit.split(",")], FIT_IMAGES)
        return

    real = json.loads((ROOT / "tests/fixtures/real_photo_boxes.json").read_text())
    if Path(real["image"]).is_file():
        gt = np.array(list(real["boxes"].values()), np.float32)
        proposer_report("real PFN-PIC photo", [(load_image(real["image"]), gt)], args.repeat)
    else:
        print(f"real photo {real['image']} not found: skipped")

    if args.synth_images:
        from core_model.data.synth import generate
        with tempfile.TemporaryDirectory() as tmp:
            generate("tabletop", Path(tmp), images=args.synth_images, seed=args.seed,
                     progress=False)
            images, records = folder_images(Path(tmp), args.synth_images)
            proposer_report(f"generated tabletop scenes (seed {args.seed})", images, args.repeat)
            simulator_report("generated tabletop scenes", records, args.seed)

    if args.data:
        images, records = folder_images(args.data, args.limit)
        proposer_report(str(args.data), images, args.repeat)
        simulator_report(str(args.data), records, args.seed)


if __name__ == "__main__":
    main()
