"""What an instruction means, and which objects of a scene fit that meaning.

A meaning is (mentions, location, relation):
- mentions: attribute -> value, e.g. {"colour": "red", "kind": "bottle"} ("the red bottle");
- location: ("place", "tl") "in the upper left box", ("side", "left") "on the left side",
  ("place", "shelf/2") "on the middle shelf", ("furniture", "shelf") "on the shelf";
- relation: ("next_to", (a,)), ("left_of", (a,)), ("right_of", (a,)), ("above", (a,)),
  ("below", (a,)), ("between", (a, b)) to anchor objects, or an extreme among the other
  matches: ("leftmost", ()), ("rightmost", ()), ("topmost", ()), ("bottommost", ()).

Relations are decided on visible boxes with a margin: a relation is True, False or None
(too close to call). `resolve` keeps every object that is not clearly ruled out, so a meaning
that resolves to exactly one object picks it out without doubt. The same code generates the
instructions and, in the tests, checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .world import SceneObject, SynthScene

ANCHORED = ("next_to", "left_of", "right_of", "above", "below", "between")
EXTREMES = ("leftmost", "rightmost", "topmost", "bottommost")
SIDES = {"left": ("tl", "bl"), "right": ("tr", "br"), "top": ("tl", "tr"),
         "bottom": ("bl", "br")}


@dataclass(frozen=True)
class Meaning:
    mentions: tuple[tuple[str, str], ...]          # sorted (attribute, value) pairs
    location: tuple[str, str] | None = None
    relation: tuple[str, tuple[int, ...]] | None = None

    @staticmethod
    def of(mentions: dict[str, str], location=None, relation=None) -> Meaning:
        return Meaning(tuple(sorted(mentions.items())), location, relation)

    @property
    def mention_dict(self) -> dict[str, str]:
        return dict(self.mentions)


def matches(obj: SceneObject, mentions) -> bool:
    pairs = mentions.items() if isinstance(mentions, dict) else mentions
    return all(getattr(obj, k) == v for k, v in pairs)


def located(obj: SceneObject, location: tuple[str, str] | None) -> bool:
    if location is None:
        return True
    kind, value = location
    if kind == "place":
        return obj.place == value
    if kind == "side":
        return obj.place in SIDES[value]
    if kind == "furniture":
        return obj.place.split("/")[0] == value
    raise ValueError(f"unknown location kind {kind!r}")


def attribute_matches(scene: SynthScene, mentions) -> list[int]:
    """Objects whose attributes fit `mentions` (memoised on the scene, which does not change
    once drawn)."""
    key = ("attr", tuple(sorted(mentions.items() if isinstance(mentions, dict) else mentions)))
    if key not in scene.memo:
        scene.memo[key] = [i for i, o in enumerate(scene.objects) if matches(o, mentions)]
    return scene.memo[key]


def _gap(a: SceneObject, b: SceneObject) -> float:
    dx = max(0, max(a.box[0], b.box[0]) - min(a.box[2], b.box[2]))
    dy = max(0, max(a.box[1], b.box[1]) - min(a.box[3], b.box[3]))
    return float(np.hypot(dx, dy))


def _directional(c: SceneObject, a: SceneObject, axis: int, sign: int, near: float
                 ) -> bool | None:
    """Is c on the `sign` side of a along `axis` (0: x, 1: y; -1: left/above)?"""
    lo, hi = (0, 2) if axis == 0 else (1, 3)
    olo, ohi = (1, 3) if axis == 0 else (0, 2)
    cc, ac = (c.box[lo] + c.box[hi]) / 2, (a.box[lo] + a.box[hi]) / 2
    ahead = sign * (cc - ac)                                      # > 0: on the asked side
    gap = (a.box[lo] - c.box[hi]) if sign < 0 else (c.box[lo] - a.box[hi])
    cross = min(c.box[ohi], a.box[ohi]) - max(c.box[olo], a.box[olo])   # overlap across
    small = min(c.box[ohi] - c.box[olo], a.box[ohi] - a.box[olo])
    if ahead <= 0 or cross < -near or gap > 5 * near:
        return False
    if gap > -0.15 * small and cross >= 0.3 * small and gap <= 3 * near:
        return True
    return None


def relation_truth(scene: SynthScene, i: int, relation: tuple[str, tuple[int, ...]]
                   ) -> bool | None:
    """Does object i stand in `relation` to its anchors? True, False or None (unclear)."""
    key = ("rel", i, relation)
    if key not in scene.memo:
        scene.memo[key] = _relation_truth(scene, i, relation)
    return scene.memo[key]


def _relation_truth(scene: SynthScene, i: int, relation: tuple[str, tuple[int, ...]]
                    ) -> bool | None:
    kind, anchors = relation
    c = scene.objects[i]
    if i in anchors:
        return False
    ref = [scene.objects[a] for a in anchors]
    if any(a.place != c.place for a in ref):
        return False
    near = scene.near
    if kind == "next_to":
        g = _gap(c, ref[0])
        return True if g <= near else False if g > 2.2 * near else None
    if kind in ("left_of", "right_of"):
        return _directional(c, ref[0], 0, -1 if kind == "left_of" else 1, near)
    if kind in ("above", "below"):
        return _directional(c, ref[0], 1, -1 if kind == "above" else 1, near)
    if kind == "between":
        a, b = ref
        pa, pb, pc = (np.array([o.cx, o.cy]) for o in (a, b, c))
        v = pb - pa
        length = float(np.linalg.norm(v))
        if length < 1:
            return False
        t = float(np.dot(pc - pa, v)) / length ** 2
        d = abs(float(v[0] * (pc - pa)[1] - v[1] * (pc - pa)[0])) / length
        if t < 0 or t > 1 or d > 0.6 * length:
            return False
        if 0.25 <= t <= 0.75 and d <= 0.25 * length and length <= 8 * near:
            return True
        return None
    raise ValueError(f"unknown relation {kind!r}")


def _extreme(scene: SynthScene, candidates: list[int], kind: str) -> list[int]:
    """The candidate furthest in that direction; every candidate within half the "near"
    distance of it when the lead is too small to see."""
    if not candidates:
        return []
    axis_value = {"leftmost": lambda o: o.cx, "rightmost": lambda o: -o.cx,
                  "topmost": lambda o: o.cy, "bottommost": lambda o: -o.cy}[kind]
    values = [axis_value(scene.objects[i]) for i in candidates]
    best = min(values)
    return [i for i, v in zip(candidates, values, strict=True) if v - best < scene.near / 2]


def resolve(scene: SynthScene, meaning: Meaning, among: list[int] | None = None) -> list[int]:
    """Every object the meaning could refer to (exactly one when it is unambiguous).
    `among`, when given, must be `attribute_matches(scene, meaning.mentions)` (a shortcut)."""
    if among is None:
        among = attribute_matches(scene, meaning.mentions)
    found = [i for i in among if located(scene.objects[i], meaning.location)]
    if meaning.relation is None:
        return found
    kind, _ = meaning.relation
    if kind in EXTREMES:
        return _extreme(scene, found, kind)
    return [i for i in found if relation_truth(scene, i, meaning.relation) is not False]


def picks_out(scene: SynthScene, meaning: Meaning, target: int,
              among: list[int] | None = None) -> bool:
    """The meaning refers to `target` and nothing else, with its relation clearly true."""
    if resolve(scene, meaning, among) != [target]:
        return False
    if meaning.relation and meaning.relation[0] in ANCHORED:
        return relation_truth(scene, target, meaning.relation) is True
    return True


def needs_context(scene: SynthScene, meaning: Meaning) -> bool:
    """With its attribute words alone, would the instruction fit more than one object?"""
    return len(attribute_matches(scene, meaning.mentions)) > 1
