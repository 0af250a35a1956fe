"""A toy dataset in the PFN-PIC layout for training tests: coloured blocks on grey, named by
colour, so a tiny model can learn it in a few steps. Not a benchmark (that is `tdu synth`)."""

import json
from pathlib import Path

import cv2
import numpy as np

COLOURS = {"red": (220, 40, 40), "green": (40, 180, 60), "blue": (40, 70, 220),
           "yellow": (230, 210, 40), "white": (245, 245, 245), "black": (20, 20, 20)}


PLACES = ("tl", "tr", "bl", "br")
PLACE_WORDS = {"tl": "upper left", "tr": "upper right", "bl": "lower left", "br": "lower right"}


def make_toy_dataset(root: Path, images: tuple[int, int, int] = (12, 4, 4), seed: int = 0,
                     size: tuple[int, int] = (160, 120), places: bool = False) -> Path:
    """places: each block lies in a quadrant "bin" its attributes name, and its second
    instruction names that bin, as generated data records them."""
    rng = np.random.default_rng(seed)
    (root / "image_file").mkdir(parents=True, exist_ok=True)
    names = list(COLOURS)
    counter = 0
    for split, count in zip(("train", "validation", "test"), images, strict=True):
        lines = []
        for _ in range(count):
            w, h = size
            img = np.full((h, w, 3), 128, np.uint8)
            objects = []
            colours = rng.choice(len(names), size=4, replace=False)
            for k, c in enumerate(colours):
                x = 8 + (k % 2) * 76 + int(rng.integers(0, 20))
                y = 8 + (k // 2) * 56 + int(rng.integers(0, 12))
                bw, bh = int(rng.integers(30, 50)), int(rng.integers(25, 40))
                cv2.rectangle(img, (x, y), (x + bw, y + bh), COLOURS[names[c]], -1)
                obj = {"bbox": {"x": x, "y": y, "width": bw, "height": bh},
                       "dest_box": "tl", "kind": "box" if k % 2 else "ball",
                       "instructions": [f"grab the {names[c]} block",
                                        f"pick up the {names[c]} one"]}
                if places:
                    place = PLACES[k]
                    obj["attributes"] = {"place": place}
                    obj["instructions"][1] = f"the {names[c]} one in the {PLACE_WORDS[place]} box"
                    obj["instruction_info"] = [{"location": None},
                                               {"location": {"type": "place", "value": place}}]
                objects.append(obj)
            name = f"{counter}.png"
            counter += 1
            cv2.imwrite(str(root / "image_file" / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            description = " and ".join(f"a {names[c]} block" for c in colours[:2])
            lines.append(json.dumps({"image_file": name, "pcd_file": None, "objects": objects,
                                     "descriptions": [description + " on grey"]}))
        (root / f"en.{split}.jsonl").write_text("\n".join(lines) + "\n")
    return root
