"""What a generated scene is: objects with attributes, a place, a visible box and a planted
cause when the image itself makes the object hard (ER, IVI).

The two image-made causes are decided by fixed rules on what the camera sees, so they can be
checked against the data:
- IVI: the visible box is at most `IVI_MIN_SIDE` px on its short side or `IVI_MAX_AREA` px in
  area (a thin pen, a tiny battery): a region crop holds too little of it.
- ER: other objects fill at least `ER_OTHERS` of the object's visible box (a long thing lying
  diagonally over its neighbours): the region holds too much that is not it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .compose import Stage

IVI_MIN_SIDE = 8
IVI_MAX_AREA = 256
ER_OTHERS = 0.2
MIN_VISIBLE = 0.6     # an object whose visible pixels fall below this share of its own is dropped


@dataclass
class SceneObject:
    kind: str
    colour: str
    pattern: str
    size: str
    place: str                                   # "tl" ... or "shelf/2", "table", ...
    dest: str = ""                               # where the instruction wants it moved
    box: tuple[int, int, int, int] = (0, 0, 0, 0)   # visible x1, y1, x2, y2 (x2, y2 exclusive)
    planted: str | None = None                   # "ER" | "IVI" | None

    @property
    def cx(self) -> float:
        return (self.box[0] + self.box[2]) / 2

    @property
    def cy(self) -> float:
        return (self.box[1] + self.box[3]) / 2

    @property
    def width(self) -> int:
        return self.box[2] - self.box[0]

    @property
    def height(self) -> int:
        return self.box[3] - self.box[1]

    def attributes(self) -> dict[str, str]:
        return {"kind": self.kind, "colour": self.colour, "pattern": self.pattern,
                "size": self.size}


@dataclass
class SynthScene:
    domain: str                                  # "tabletop" | "room"
    image: np.ndarray                            # [H, W, 3] uint8 RGB
    objects: list[SceneObject]
    places: tuple[str, ...]                      # every place of this scene, in reading order
    near: float = 20.0                           # "next to" distance in pixels
    memo: dict = field(default_factory=dict, repr=False, compare=False)  # see `semantics`

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def height(self) -> int:
        return int(self.image.shape[0])


def planted_cause(box: tuple[int, int, int, int], others_inside: int) -> str | None:
    x1, y1, x2, y2 = box
    w, h = x2 - x1, y2 - y1
    if min(w, h) <= IVI_MIN_SIDE or w * h <= IVI_MAX_AREA:
        return "IVI"
    if others_inside >= ER_OTHERS * w * h:
        return "ER"
    return None


def settle(stage: Stage, objects: list[SceneObject], hints: list[tuple[int, int, int, int]],
           drawn: list[int]) -> list[SceneObject]:
    """Give each object its visible box and image-made cause; drop objects hidden too much.
    `drawn[i]` is the number of solid pixels object i had when it was drawn."""
    kept: list[SceneObject] = []
    seen_all = stage.visible_boxes(len(objects), hints)
    for i, (obj, seen, full) in enumerate(zip(objects, seen_all, drawn, strict=True)):
        if seen is None or seen[1] < MIN_VISIBLE * full:
            continue
        obj.box = seen[0]
        obj.planted = planted_cause(obj.box, stage.others_in_box(obj.box, me=i))
        kept.append(obj)
    return kept
