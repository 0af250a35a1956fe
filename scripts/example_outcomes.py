"""Which of the bundled scene's instructions each of two models gets right (top-1), to choose
the viewer's example instructions: the scene is regenerated from its seed (viewer/make_assets.py
made it), so every object's three instructions and their targets are known.

    python scripts/example_outcomes.py --old A --new B [--seed 0]

Prints one line per instruction: old right?, new right?, its kinds, the text.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from core_model import Scene, Scorer
from core_model.data.formats import read_split
from core_model.data.scene import load_image
from core_model.data.synth import generate
from core_model.scoring.predictions import top1
from viewer.regions import EXAMPLE_REGIONS, load_regions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", required=True, help="checkpoint or run")
    parser.add_argument("--new", required=True, help="checkpoint or run")
    parser.add_argument("--seed", type=int, default=0, help="the bundled scene's seed")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        generate("tabletop", Path(tmp), images=1, seed=args.seed, fractions=(1.0, 0.0, 0.0),
                 overwrite=True, progress=False)
        record = read_split(tmp, "train").records[0]
        image = load_image(record.image_path)
    boxes = load_regions(EXAMPLE_REGIONS).boxes
    scene = Scene(boxes=boxes, image=image)
    scorers = [Scorer.from_checkpoint(path) for path in (args.old, args.new)]
    prepared = [s.prepare(scene) for s in scorers]
    right = np.zeros(2, int)
    total = 0
    for obj in record.objects:
        infos = obj.extra.get("instruction_info") or [{}] * len(obj.instructions)
        for text, info in zip(obj.instructions, infos, strict=False):
            outcomes = [top1(s.score(p, text).probs, boxes, obj.box_xyxy).correct
                        for s, p in zip(scorers, prepared, strict=True)]
            right += outcomes
            total += 1
            marks = " ".join("right" if o else "WRONG" for o in outcomes)
            print(f"{marks:11s}  {','.join(info.get('kinds') or []):40s}  {text}")
    print(f"top-1: old {right[0]}/{total}, new {right[1]}/{total}")


if __name__ == "__main__":
    main()
