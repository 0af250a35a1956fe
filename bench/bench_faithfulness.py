"""Faithfulness of explanations: delete (or insert) the words and the context regions each method
ranks highest and watch p of the model's original decision (the perturbation test of Chefer,
Gur & Wolf, ICCV 2021). Deletion: a lower area means the method found what the decision rests
on; insertion: every unit starts deleted and the top-ranked come back, a higher area is better.

Methods: last-layer attention, attention averaged over layers, rollout (each the head token's
row, heads averaged; core_model/scoring/attention.py), relevance and gradient x input
(core_model/scoring/explain.py), occlusion (the drop in p when the unit alone is hidden;
core_model/scoring/probes.py) and a random order. Word scores are summed over a word's pieces;
gradient x input ranks by its signed value (what pushes p up first). The decision's own region
is never deleted. k runs 0 .. K; a sample with fewer than k units has them all deleted.

    tdu synth --domain tabletop --out /tmp/faith --images 12 --seed 0 --split-fractions 0,0,1 \
        --quiet
    python bench/bench_faithfulness.py --data /tmp/faith --samples 40 --out faithfulness.png

Without --data it generates that split in a temporary folder first.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from core_model.data.scene import Scene, load_image
from core_model.scoring.attention import rollout, select
from core_model.scoring.explain import word_scores
from core_model.scoring.probes import (
    curve_area,
    occlude_regions,
    occlude_words,
    perturbation_curves,
)
from core_model.scoring.scorer import Scorer
from drawing.curves import line_chart
from recordings.source import open_split

sys.path.insert(0, str(Path(__file__).parent))
from bench_scorer import cpu_name  # noqa: E402

METHODS = ("last-layer attention", "mean attention", "rollout", "relevance", "gradient x input",
           "occlusion", "random")
CURVES = (("words", False), ("words", True), ("regions", False), ("regions", True))


def method_scores(scorer: Scorer, scene, text: str, candidate: int, word_mode: str,
                  rng: np.random.Generator) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """method -> (word scores [words], context region scores [N]), higher = more important."""
    result = scorer.score(scene, text, attention=[candidate])
    attn, layout, encoding = result.attention_of(candidate), result.layout, result.encoding
    head = scorer.model.head_token(layout)
    explanation = scorer.explain(scene, text, candidates=[candidate])
    rows = {"last-layer attention": select(attn, attn.shape[0] - 1)[head],
            "mean attention": select(attn)[head], "rollout": rollout(attn)[head],
            "relevance": explanation.row(candidate),
            "gradient x input": explanation.row(candidate, "grad_input")}
    scores = {m: (word_scores(encoding, r[layout.text]), r[layout.context])
              for m, r in rows.items()}
    words = occlude_words(scorer, scene, text, mode=word_mode, selected=candidate,
                          candidates=[candidate])
    regions = occlude_regions(scorer, scene, text, selected=candidate, candidates=[candidate])
    scores["occlusion"] = (-words.selected_delta, -np.nan_to_num(regions.selected_delta))
    scores["random"] = (rng.random(len(encoding.words)), rng.random(layout.num_regions))
    return scores


def order(scores: np.ndarray, exclude: int | None = None) -> list[int]:
    ranked = [int(i) for i in np.argsort(-scores, kind="stable")]
    return [i for i in ranked if i != exclude]


def run_sample(scorer: Scorer, scene: Scene, text: str, args, rng) -> dict:
    """Curves [methods, K + 1] for each of CURVES, for the model's decision on this scene."""
    prepared = scorer.prepare(scene)
    decision = scorer.score(prepared, text).best
    scores = method_scores(scorer, prepared, text, decision, args.word_mode, rng)
    out = {}
    for kind, insertion in CURVES:
        orders = [order(scores[m][0]) if kind == "words" else order(scores[m][1], decision)
                  for m in METHODS]
        out[kind, insertion] = perturbation_curves(
            scorer, prepared, text, orders, kind=kind, candidate=decision, insertion=insertion,
            steps=args.max_words if kind == "words" else args.max_regions,
            word_mode=args.word_mode)
    return out


def samples_of(scorer: Scorer, data: Path, count: int):
    """`count` (scene, instruction) pairs spread evenly over the test split."""
    dataset = open_split(scorer, data, "test", size=None, progress=False)
    pairs = list(dict.fromkeys((s.image_file, s.instruction) for s in dataset.samples))
    if not pairs:
        raise SystemExit(f"{data} has no test samples")
    picked = [pairs[i] for i in np.unique(np.linspace(0, len(pairs) - 1, count).astype(int))]
    features = dataset.config.region_features in ("precomputed", "backbone")
    for image_file, text in picked:
        record, regions = dataset.records[image_file], dataset.regions[image_file]
        scene = Scene(boxes=regions.boxes, image=load_image(record.image_path),
                      features=regions.inputs if features else None, width=record.width,
                      height=record.height)
        yield scene, text


def interval(values: np.ndarray) -> str:
    """mean +- the normal 95 % half-width."""
    half = 1.96 * values.std(ddof=1) / np.sqrt(len(values)) if len(values) > 1 else float("nan")
    return f"{values.mean():.3f} ± {half:.3f}"


def table(areas: dict) -> str:
    head = ("| method | words deleted (↓) | words inserted (↑) | regions deleted (↓) "
            "| regions inserted (↑) |")
    lines = [head, "|" + "---|" * 5]
    for i, m in enumerate(METHODS):
        lines.append(f"| {m} | " + " | ".join(interval(areas[c][:, i]) for c in CURVES) + " |")
    return "\n".join(lines)


def figure(curves: dict) -> np.ndarray:
    panels = []
    for kind, insertion in CURVES:
        mean = np.mean(curves[kind, insertion], axis=0)
        panels.append(line_chart({m: mean[i] for i, m in enumerate(METHODS)},
                                 title=f"{kind} {'inserted' if insertion else 'deleted'}",
                                 x_label=f"k {kind}", y_label="p(decision)", size=(560, 360)))
    return np.concatenate([np.concatenate(panels[:2], 1), np.concatenate(panels[2:], 1)], 0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=None,
                   help="a dataset folder with a test split (default: generate one)")
    p.add_argument("--images", type=int, default=12, help="images to generate without --data")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint", default=None, help="default: the shipped demo model")
    p.add_argument("--samples", type=int, default=40)
    p.add_argument("--max-words", type=int, default=6)
    p.add_argument("--max-regions", type=int, default=8)
    p.add_argument("--word-mode", choices=("mask", "drop"), default="mask")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("faithfulness.png"))
    args = p.parse_args()
    if args.samples < 2 or args.max_words < 1 or args.max_regions < 1:
        p.error("--samples >= 2, --max-words and --max-regions >= 1")
    torch.set_num_threads(args.threads)
    scorer = Scorer.default() if args.checkpoint is None else Scorer.from_checkpoint(
        args.checkpoint)
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data
        if data is None:
            data = Path(tmp) / "synth"
            subprocess.run([sys.executable, "-m", "core_model.cli", "synth", "--domain",
                            "tabletop", "--out", str(data), "--images", str(args.images),
                            "--seed", str(args.seed), "--split-fractions", "0,0,1", "--quiet"],
                           check=True)
        start = time.perf_counter()
        rng = np.random.default_rng(args.seed)
        runs = [run_sample(scorer, scene, text, args, rng)
                for scene, text in samples_of(scorer, data, args.samples)]
    seconds = time.perf_counter() - start
    curves = {c: np.stack([r[c] for r in runs]) for c in CURVES}
    cv2.imwrite(str(args.out), cv2.cvtColor(figure(curves), cv2.COLOR_RGB2BGR))
    print(f"{cpu_name()}, {torch.get_num_threads()} thread(s), load average "
          f"{os.getloadavg()[0]:.1f}; {len(runs)} samples in {seconds:.0f} s; checkpoint "
          f"{getattr(scorer, 'checkpoint', args.checkpoint)}; words {args.word_mode}ed, "
          f"K = {args.max_words} words, {args.max_regions} regions; figure {args.out}\n")
    print("Area under p(decision) against k (k scaled to [0, 1]), mean ± 95 % CI (normal):\n")
    print(table({c: curve_area(v) for c, v in curves.items()}))


if __name__ == "__main__":
    main()
