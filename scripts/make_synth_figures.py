"""Draw the example figures in docs/synth/: generated scenes with their boxes and one instruction.

    python scripts/make_synth_figures.py

writes docs/synth/{tabletop,room}_{1,2,3}.png (--out and --count change the folder and how
many). Every object's box is drawn thin; the target of the printed instruction is magenta and
its anchor objects cyan. The figures are scaled to 512 px wide and posterised to 32 levels per
channel so that they stay small (the dataset's own PNGs are full size and exact).
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

import cv2
import numpy as np

from core_model.data.synth import make_image

OUT = Path(__file__).resolve().parents[1] / "docs" / "synth"
SEED = 2024
WIDTH = 512
MAGENTA, CYAN, WHITE = (255, 0, 255), (255, 255, 0), (235, 235, 235)   # BGR


def pick(record: dict) -> tuple[int, int]:
    """(object, instruction) to show: one that needs its context and uses a relation, if any."""
    best = (0, 0, -1)
    for i, obj in enumerate(record["objects"]):
        for k, info in enumerate(obj["instruction_info"]):
            score = (2 * info["needs_context"] + ("relation" in info["kinds"])
                     + (info["planted"] is None))
            if score > best[2]:
                best = (i, k, score)
    return best[0], best[1]


def figure(domain: str, index: int) -> np.ndarray:
    record, png = make_image(domain, SEED, index)
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    target, k = pick(record)
    info = record["objects"][target]["instruction_info"][k]
    anchors = info["relation"]["anchors"] if info["relation"] else []
    for i, obj in enumerate(record["objects"]):
        b = obj["bbox"]
        colour, width = ((MAGENTA, 2) if i == target else (CYAN, 2) if i in anchors
                         else (WHITE, 1))
        cv2.rectangle(img, (b["x"], b["y"]), (b["x"] + b["width"] - 1, b["y"] + b["height"] - 1),
                      colour, width, cv2.LINE_AA)
    text = record["objects"][target]["instructions"][k]
    tags = ", ".join(info["kinds"]) + (f"; planted {info['planted']}" if info["planted"] else "")
    lines = textwrap.wrap(f'"{text}"', 78) + [f"[{tags}]"]
    strip = np.full((14 + 22 * len(lines), img.shape[1], 3), 250, np.uint8)
    for n, line in enumerate(lines):
        cv2.putText(strip, line, (8, 22 + 22 * n), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (30, 30, 30),
                    1, cv2.LINE_AA)
    out = np.concatenate([img, strip])
    out = cv2.resize(out, (WIDTH, round(out.shape[0] * WIDTH / out.shape[1])),
                     interpolation=cv2.INTER_AREA)
    return (out // 8) * 8 + 4


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=OUT, help="folder to write (default docs/synth)")
    p.add_argument("--count", type=int, default=3, help="figures per domain (default 3)")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for domain in ("tabletop", "room"):
        for index in range(args.count):
            path = args.out / f"{domain}_{index + 1}.png"
            cv2.imwrite(str(path), figure(domain, index), [cv2.IMWRITE_PNG_COMPRESSION, 9])
            print(f"{path}  {path.stat().st_size // 1024} KB")


if __name__ == "__main__":
    main()
