"""Suggested error categories for a failure (the paper's Table III), each with a one-line reason.

A pure function of what both the recorder and the viewer's labelling page hold (the prediction,
the scene's boxes and per-candidate p, the instruction's encoding, the image's ground-truth
boxes), so the two suggest the same; only a recording made with --explain passes occlusion
(`Evidence`, below), which the page does not compute. The person labelling decides; this only
points, and a suggestion carries the regions its reason names so the page can draw them.

Categories are tried in ORDER, the most specific evidence first:
- IVI: the target (or the scored candidate) is too small or too thin for a region crop to carry
  it; a fact of the image.
- ER: the target's region spans several objects or other objects fill much of it, or the
  chosen candidate holds the target and its neighbours; a fact of the image and the detector.
- OOV: WordPiece split a word into pieces or made it [UNK]; a fact of the tokenizer, but an OOV
  word does not always matter, so it comes after the image's facts.
- AE: two different objects are within a small margin of p (and a third falls clearly behind),
  or a location phrase leaves two objects the model accepts; read from the model's own output,
  the weakest evidence.
- OCE: none of the above.

Given the scored candidate's occlusion (`Evidence`: p after masking each word or removing each
context region, core_model/scoring/probes.py), a reason may cite it, and says so ("occlusion"):
a context region whose removal flips the decision supports ER when ER fired and is otherwise
named as the confusing region for AE; a location word whose masking flips the decision while
no other word moves p by more than `Thresholds.barely` is AE evidence (the location phrase, not
what the object is, decided). Without Evidence the rules are as above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core_model.data.boxes import iou_matrix
from core_model.model.tokenizer import Encoding
from core_model.scoring.predictions import Prediction
from core_model.scoring.probes import Occlusion

CATEGORIES = ("ER", "AE", "OOV", "IVI", "OCE")   # Table III's row order
DESCRIPTIONS = {"ER": "Excessive region", "AE": "Ambiguous expression",
                "OOV": "Out-of-vocabulary word", "IVI": "Insufficient visual information",
                "OCE": "Other comprehension error"}
ORDER = ("IVI", "ER", "OOV", "AE")
LOCATION_WORDS = frozenset(
    "left right upper lower top bottom middle center centre corner front back behind next near "
    "beside between above below under side far closest nearest leftmost rightmost topmost "
    "farthest edge".split())


@dataclass(frozen=True)
class Thresholds:
    min_side: float = 10.0       # IVI: px on the short side
    min_area: float = 300.0      # IVI: px^2
    others_share: float = 0.35   # ER: share of the target's region other objects fill
    inside_share: float = 0.6    # ER: an object is inside a region when this share of it is
    margin: float = 0.1          # AE: two different objects this close in p ...
    min_rival: float = 0.25      # ... and the runner-up at least this likely
    same_object_iou: float = 0.5  # two regions with this IoU are the same object
    barely: float = 0.05         # occlusion: a word moving p less than this barely moves it


@dataclass(frozen=True)
class Evidence:
    """The scored candidate's occlusion: each word hidden alone, each context region removed
    alone (either may be missing)."""

    words: Occlusion | None = None
    regions: Occlusion | None = None


@dataclass(frozen=True)
class Suggestion:
    category: str
    reason: str
    regions: tuple[int, ...] = ()   # the regions the reason names, so a page can draw them


def suggest(prediction: Prediction, boxes, probs, encoding: Encoding, gt_boxes,
            thresholds: Thresholds = Thresholds(), *, evidence: Evidence | None = None
            ) -> list[Suggestion]:
    """Every category the evidence points to, in ORDER; [OCE] when none does.

    prediction: the failure (its `cand_idx` and `target_box` are read);
    boxes [N, 4] and probs [N]: every region of the image and its p for this instruction;
    gt_boxes [M, 4]: the image's ground-truth objects (the target among them);
    evidence: the candidate's occlusion, which reasons may cite."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    probs = np.asarray(probs, dtype=np.float64).reshape(-1)
    gt = np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 4)
    if len(probs) != len(boxes):
        raise ValueError(f"{len(boxes)} boxes but {len(probs)} probabilities")
    cand = prediction.cand_idx
    if not 0 <= cand < len(boxes):
        raise ValueError(f"cand_idx {cand} is not one of the {len(boxes)} regions")
    target = np.asarray(prediction.target_box, dtype=np.float64)
    found = {
        "IVI": _small(target, boxes[cand], cand, thresholds),
        "ER": _excessive(target, boxes, cand, gt, thresholds),
        "OOV": (_oov(encoding), ()),
        "AE": _ambiguous(boxes, probs, encoding, thresholds),
    }
    if evidence is not None:
        _cite(found, evidence, cand, len(boxes), thresholds)
    out = [Suggestion(c, *found[c]) for c in ORDER if found[c][0]]
    return out or [Suggestion("OCE", "no sign of ER, AE, OOV or IVI: a comprehension error")]


def _size(box: np.ndarray) -> tuple[float, float]:
    return float(box[2] - box[0]), float(box[3] - box[1])


Found = tuple[str, tuple[int, ...]]   # a reason ("" when the rule does not fire), its regions


def _small(target: np.ndarray, cand_box: np.ndarray, cand: int, t: Thresholds) -> Found:
    for name, box, regions in (("the target", target, ()),
                               (f"candidate r{cand}", cand_box, (cand,))):
        w, h = _size(box)
        if min(w, h) < t.min_side or w * h < t.min_area:
            shape = "thin" if min(w, h) < t.min_side and w * h >= t.min_area else "small"
            return (f"{name} is {w:.0f} x {h:.0f} px: too {shape} for its region to show it",
                    regions)
    return "", ()


def _excessive(target: np.ndarray, boxes: np.ndarray, cand: int, gt: np.ndarray,
               t: Thresholds) -> Found:
    """The target's own region (its best match among the regions) holds other objects, or a
    wrongly chosen candidate holds the target together with other objects."""
    own = int(np.argmax(_iou(boxes, target)))
    region = boxes[own]
    inside = int(sum(_share_inside(g, region) >= t.inside_share for g in gt))
    if inside >= 2:
        return f"the target's region r{own} spans {inside} objects", (own,)
    owner = int(np.argmax(_iou(gt, region))) if len(gt) else -1
    filled = _filled(region, [g for j, g in enumerate(gt) if j != owner])
    if filled >= t.others_share:
        return f"other objects fill {filled:.0%} of the target's region r{own}", (own,)
    if cand != own and _share_inside(target, boxes[cand]) >= t.inside_share:
        others = int(sum(_share_inside(g, boxes[cand]) >= t.inside_share for g in gt)) - 1
        if others >= 1:
            plural = "s" if others > 1 else ""
            return (f"candidate r{cand} spans the target and {others} other object{plural}",
                    (cand,))
    return "", ()


def _iou(boxes: np.ndarray, box: np.ndarray) -> np.ndarray:
    return iou_matrix(boxes.astype(np.float32), box[None].astype(np.float32))[:, 0]


def _share_inside(obj: np.ndarray, region: np.ndarray) -> float:
    w = max(0.0, min(obj[2], region[2]) - max(obj[0], region[0]))
    h = max(0.0, min(obj[3], region[3]) - max(obj[1], region[1]))
    area = (obj[2] - obj[0]) * (obj[3] - obj[1])
    return w * h / area if area > 0 else 0.0


def _filled(region: np.ndarray, others: list[np.ndarray]) -> float:
    """Share of the region's pixels covered by any of the other boxes (their union)."""
    x1, y1 = int(np.floor(region[0])), int(np.floor(region[1]))
    x2, y2 = max(x1 + 1, int(np.ceil(region[2]))), max(y1 + 1, int(np.ceil(region[3])))
    mask = np.zeros((y2 - y1, x2 - x1), dtype=bool)
    for b in others:
        bx1, by1 = max(int(round(b[0])) - x1, 0), max(int(round(b[1])) - y1, 0)
        bx2, by2 = min(int(round(b[2])) - x1, x2 - x1), min(int(round(b[3])) - y1, y2 - y1)
        if bx2 > bx1 and by2 > by1:
            mask[by1:by2, bx1:bx2] = True
    return float(mask.mean())


def _oov(encoding: Encoding) -> str:
    words = encoding.oov_words
    if not words:
        return ""
    shown = ", ".join(f"\"{w.text}\" -> {' '.join(w.pieces)}" for w in words[:3])
    more = f" (+{len(words) - 3} more)" if len(words) > 3 else ""
    return f"WordPiece splits {shown}{more}"


def _ambiguous(boxes: np.ndarray, probs: np.ndarray, encoding: Encoding, t: Thresholds
               ) -> Found:
    """Two objects, not a flat scene: the third-best object must fall clearly behind them."""
    top = _best_apart(boxes, probs, [], t)
    rival = _best_apart(boxes, probs, [top], t)
    if rival is None:
        return "", ()
    third = _best_apart(boxes, probs, [top, rival], t)
    p, q = probs[top], probs[rival]
    behind = -1.0 if third is None else probs[third]
    if q >= t.min_rival and p - q <= t.margin and behind < q - t.margin:
        return (f"r{top} and r{rival} are different objects with p {p:.2f} and {q:.2f}",
                (top, rival))
    place = [w.text for w in encoding.words if w.text.lower() in LOCATION_WORDS]
    if place and q >= 0.5 > behind:
        return (f"\"{' '.join(place)}\" leaves two objects the model accepts: r{top} "
                f"(p {p:.2f}) and r{rival} (p {q:.2f})", (top, rival))
    return "", ()


def _cite(found: dict[str, Found], evidence: Evidence, cand: int, n: int, t: Thresholds
          ) -> None:
    """Add occlusion's evidence to the ER and AE findings (in place)."""
    for name, occ in (("words", evidence.words), ("regions", evidence.regions)):
        if occ is not None and (occ.selected != cand or len(occ.base) != n):
            raise ValueError(f"the {name} occlusion is of candidate {occ.selected} in a scene "
                             f"of {len(occ.base)} regions, not of candidate {cand} of {n}")
    region = _flipping_region(evidence.regions, cand)
    place = _location_decides(evidence.words, t)
    if region is not None:
        r, text = region
        if found["ER"][0]:
            found["ER"] = _supported(found["ER"], text, (r,))
        elif found["AE"][0]:
            found["AE"] = _supported(found["AE"], text, (r,))
        else:
            found["AE"] = (f"occlusion: {text}: r{r} is the confusing region", (r,))
    if place is not None:
        if found["AE"][0]:
            found["AE"] = _supported(found["AE"], place, ())
        else:
            found["AE"] = (f"occlusion: {place}: the location phrase decides", (cand,))


def _supported(finding: Found, text: str, regions: tuple[int, ...]) -> Found:
    reason, named = finding
    return f"{reason}; occlusion supports it: {text}", named + tuple(
        r for r in regions if r not in named)


def _flips(base: float, after: float) -> bool:
    return (base > 0.5) != (after > 0.5)   # the decision is p > 0.5 (predictions.py)


def _flipping_region(occ: Occlusion | None, cand: int) -> tuple[int, str] | None:
    """The context region whose removal alone flips the decision and moves p most."""
    if occ is None:
        return None
    base, delta = float(occ.base[cand]), occ.selected_delta
    flipping = [r for r in range(len(delta))
                if not np.isnan(delta[r]) and _flips(base, base + delta[r])]
    if not flipping:
        return None
    r = max(flipping, key=lambda k: abs(delta[k]))
    return r, f"removing r{r} flips the decision (p {base:.2f} -> {base + delta[r]:.2f})"


def _location_decides(occ: Occlusion | None, t: Thresholds) -> str | None:
    """A location word whose masking flips the decision while no other word moves p by more
    than `t.barely`: the text that says so, else None."""
    if occ is None or not occ.units:
        return None
    base, delta = float(occ.base[occ.selected]), np.nan_to_num(occ.selected_delta)
    place = [w for w, u in enumerate(occ.units) if u.lower() in LOCATION_WORDS]
    other = [w for w in range(len(occ.units)) if w not in place]
    flipping = [w for w in place if _flips(base, base + delta[w])]
    if not flipping or (other and max(abs(delta[w]) for w in other) >= t.barely):
        return None
    w = max(flipping, key=lambda k: abs(delta[k]))
    text = f"masking \"{occ.units[w]}\" moves p by {delta[w]:+.2f}"
    if other:
        o = max(other, key=lambda k: abs(delta[k]))
        text += f" while masking \"{occ.units[o]}\" moves it by {delta[o]:+.2f}"
    return text


def _best_apart(boxes: np.ndarray, probs: np.ndarray, taken: list[int], t: Thresholds
                ) -> int | None:
    """The most likely region that is not the same object as any region in `taken`."""
    free = np.ones(len(boxes), dtype=bool)
    for k in taken:
        free &= _iou(boxes, boxes[k]) < t.same_object_iou
    return int(np.flatnonzero(free)[np.argmax(probs[free])]) if free.any() else None
