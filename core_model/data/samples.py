"""MLU-FI samples as the paper builds them: detector regions labelled by IoU with the target.

A region with IoU > 0.7 with the target's box is a positive candidate, one with IoU < 0.3 a
negative, anything between is dropped; one negative is drawn per positive so the classes balance.
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from .boxes import iou_matrix
from .pfnpic import ImageRecord

POSITIVE_IOU, NEGATIVE_IOU = 0.7, 0.3

# The paper's sample counts after balancing (section V-A).
PAPER_SPLIT_SIZES: dict[str, dict[str, int]] = {
    "tabletop": {"train": 63_330, "validation": 710, "test": 612},   # PFN-PIC
    "room": {"train": 2_048, "validation": 210, "test": 232},        # WRS-UniALT
}


@dataclass
class Sample:
    id: str
    image_file: str
    object_index: int
    instruction_index: int
    instruction: str
    cand_idx: int            # index into the image's region list
    cand_box: list[float]    # xyxy pixels
    gt_box: list[float]
    iou: float
    label: int               # 1: the candidate is the target
    info: dict = field(default_factory=dict)  # generated data: kinds, needs_context, planted, ...

    @property
    def pair(self) -> tuple[str, int, int]:
        """The (image, object, instruction) a positive and its negative share."""
        return self.image_file, self.object_index, self.instruction_index

    def to_json(self) -> dict:
        return asdict(self)


def stable_seed(*parts: object) -> int:
    """A seed that depends only on its parts, so one image's samples never depend on the others."""
    digest = hashlib.sha256("/".join(map(str, parts)).encode()).digest()
    return int.from_bytes(digest[:8], "little")


def label_regions(regions: np.ndarray, gt_box: np.ndarray) -> tuple[int | None, np.ndarray,
                                                                     np.ndarray]:
    """(best positive region or None, negative pool, IoU of every region with the target)."""
    ious = iou_matrix(regions, gt_box[None])[:, 0]
    best = int(np.argmax(ious)) if len(ious) else None
    positive = best if best is not None and ious[best] > POSITIVE_IOU else None
    return positive, np.where(ious < NEGATIVE_IOU)[0], ious


def region_owners(record: ImageRecord, regions: np.ndarray) -> np.ndarray:
    """[K] index into record.objects of the object each region mostly covers (IoU >= 0.5), or
    -1 for background and parts."""
    if not record.objects or len(regions) == 0:
        return np.full(len(regions), -1)
    iou = iou_matrix(regions, record.gt_boxes)
    owner = iou.argmax(1)
    return np.where(iou[np.arange(len(regions)), owner] >= 0.5, owner, -1)


def same_kind_regions(record: ImageRecord, owners: np.ndarray, target: int,
                      negatives: np.ndarray) -> np.ndarray:
    """The negatives on another object of the target's kind (`owners` from `region_owners`):
    the ones only the instruction's location or relation words tell apart. Empty where the data
    names no kinds (real PFN-PIC)."""
    kinds = [o.extra.get("kind") for o in record.objects]
    if kinds[target] is None:
        return negatives[:0]
    same = [o >= 0 and o != target and kinds[o] == kinds[target] for o in owners[negatives]]
    return negatives[np.array(same, dtype=bool)]


def image_samples(record: ImageRecord, regions: np.ndarray, seed: int = 0,
                  hard_negatives: float = 0.0, place_swaps: float = 0.0) -> list[Sample]:
    """Every (object, instruction) of one image with a positive region gives a positive and one
    uniformly drawn negative; pairs without a region above 0.7 give nothing.

    hard_negatives: the chance that the negative is drawn instead from the regions on another
    object of the target's kind, where there are any (training only: a uniform draw gives such
    negatives to 2 % of the pairs, and they are the ones a model gets wrong most).
    place_swaps: the chance that the negative is instead the positive region under the
    instruction with its box changed to another (generated tabletop data, where the instruction
    info says which box it names): a negative only the place words can reject.
    An instruction whose info says "absent" (it names an object the scene lacks; `tdu data
    perturb --kind absent`) means no region: its "positive" is labelled 0 too."""
    rng = np.random.default_rng(stable_seed(seed, record.image_file))
    hard_rng = np.random.default_rng(stable_seed(seed, record.image_file, "hard"))
    swap_rng = np.random.default_rng(stable_seed(seed, record.image_file, "place"))
    if place_swaps > 0:
        from .synth.grammar import swap_place
    stem = record.image_file.rsplit(".", 1)[0]
    owners = region_owners(record, regions) if hard_negatives > 0 else None
    out: list[Sample] = []
    for position, obj in enumerate(record.objects):
        positive, negatives, ious = label_regions(regions, obj.box_xyxy)
        if positive is None or len(negatives) == 0:
            continue
        same_kind = (same_kind_regions(record, owners, position, negatives)
                     if owners is not None else negatives[:0])
        infos = obj.extra.get("instruction_info") or []
        for k, instruction in enumerate(obj.instructions):
            info = dict(infos[k]) if k < len(infos) and isinstance(infos[k], dict) else {}
            negative = int(rng.choice(negatives))
            if len(same_kind) and hard_rng.random() < hard_negatives:
                negative = int(hard_rng.choice(same_kind))
            pair = [(positive, 0 if info.get("absent") else 1, instruction, info, ""),
                    (negative, 0, instruction, info, "")]
            swapped = (swap_place(instruction, info, swap_rng)
                       if place_swaps > 0 and swap_rng.random() < place_swaps else None)
            if swapped is not None:
                text, other = swapped
                named = {"type": "place", "value": other}
                pair[1] = (positive, 0, text, {**info, "location": named, "place_swapped": True},
                           "-swap")
            for cand, label, text, sample_info, suffix in pair:
                out.append(Sample(
                    id=f"{stem}-o{obj.index}-i{k}-r{cand}{suffix}", image_file=record.image_file,
                    object_index=obj.index, instruction_index=k, instruction=text,
                    cand_idx=cand, cand_box=[round(float(v), 2) for v in regions[cand]],
                    gt_box=[round(float(v), 2) for v in obj.box_xyxy],
                    iou=round(float(ious[cand]), 4), label=label, info=sample_info))
    return out


def object_looks(record: ImageRecord) -> list[tuple[str | None, str | None]]:
    """Each object's (kind, colour), where the data names them: equal looks are look-alikes."""
    return [(o.extra.get("kind"), (o.extra.get("attributes") or {}).get("colour"))
            for o in record.objects]


def lookalike_order(record: ImageRecord, owners: np.ndarray, target: int,
                    negatives: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The negatives, those on a look-alike (same kind and colour) first, then on another
    object of the target's kind, then the rest, each tier shuffled."""
    looks = object_looks(record)
    mine = looks[target]
    tier = np.array([2 if o < 0 or o == target or mine[0] is None else
                     0 if looks[o] == mine else 1 if looks[o][0] == mine[0] else 2
                     for o in owners[negatives]], dtype=np.int64)
    shuffled = rng.permutation(len(negatives))
    return negatives[shuffled[np.argsort(tier[shuffled], kind="stable")]]


def scene_contents(record: ImageRecord) -> tuple[set[str], set[str]]:
    """The kinds and colours of an image's objects, where the data names them."""
    kinds = {o.extra.get("kind") for o in record.objects} - {None}
    colours = {(o.extra.get("attributes") or {}).get("colour") for o in record.objects} - {None}
    return kinds, colours


ABSENT_REGIONS = ("random", "group")


def image_groups(record: ImageRecord, regions: np.ndarray, seed: int = 0, size: int = 8,
                 noise: float = 0.0, absent: float = 0.0,
                 absent_regions: str = "random") -> list[Sample]:
    """Listwise training groups: per (object, instruction) with a positive region, the positive
    and `size` - 1 negatives, up to half of them on look-alikes and objects of the target's kind
    (`lookalike_order`), the rest drawn uniformly; a scene with too few negatives repeats some.
    A group's samples share `Sample.pair` and its instruction.

    noise: the chance that the group's instruction is rewritten by `noisy_instruction`.
    absent: the chance of one more group of `size` negatives under the instruction changed to
    name a kind or colour the scene does not contain (info["absent"]): no region is meant.
    absent_regions: that group's regions, drawn uniformly ("random") or the instruction's own
    group ("group": the target and its look-alikes, now all negative, so that the one word
    changed is all that flips their labels)."""
    if absent_regions not in ABSENT_REGIONS:
        raise ValueError(f"absent_regions is one of {ABSENT_REGIONS}; got {absent_regions!r}")
    from .noise import absent_instruction, noisy_instruction
    from .synth.catalog import COLOURS, KIND_NOUNS
    rng = np.random.default_rng(stable_seed(seed, record.image_file, "groups"))
    stem = record.image_file.rsplit(".", 1)[0]
    owners = region_owners(record, regions)
    present = scene_contents(record)
    out: list[Sample] = []

    def add(obj, k: int, text: str, info: dict, members: list[tuple[int, int]],
            ious: np.ndarray, suffix: str) -> None:
        for slot, (cand, label) in enumerate(members):
            out.append(Sample(
                id=f"{stem}-o{obj.index}-i{k}-g{slot}-r{cand}{suffix}",
                image_file=record.image_file, object_index=obj.index,
                instruction_index=k if not suffix else -1 - k, instruction=text,
                cand_idx=cand, cand_box=[round(float(v), 2) for v in regions[cand]],
                gt_box=[round(float(v), 2) for v in obj.box_xyxy],
                iou=round(float(ious[cand]), 4), label=label, info=info))

    for position, obj in enumerate(record.objects):
        positive, negatives, ious = label_regions(regions, obj.box_xyxy)
        if positive is None or len(negatives) == 0:
            continue
        infos = obj.extra.get("instruction_info") or []
        for k, instruction in enumerate(obj.instructions):
            info = dict(infos[k]) if k < len(infos) and isinstance(infos[k], dict) else {}
            text = instruction
            if rng.random() < noise:
                text, kind = noisy_instruction(instruction, rng)
                info = {**info, "noise": kind}
            ordered = lookalike_order(record, owners, position, negatives, rng)
            hard = [int(c) for c in ordered[:(size - 1) // 2]
                    if owners[c] >= 0 and owners[c] != position
                    and record.objects[owners[c]].extra.get("kind")
                    == obj.extra.get("kind")]
            rest = [int(c) for c in negatives if int(c) not in hard] or hard
            fill = rng.choice(rest, size=size - 1 - len(hard),
                              replace=len(rest) < size - 1 - len(hard))
            group = [positive, *hard, *map(int, fill)]
            add(obj, k, text, info, [(positive, 1)] + [(c, 0) for c in group[1:]], ious, "")
            if absent > 0 and rng.random() < absent:
                changed = absent_instruction(instruction, info.get("mentions") or {}, *present,
                                             KIND_NOUNS, tuple(COLOURS), rng)
                if changed is not None:
                    members = (group if absent_regions == "group" else
                               rng.choice(len(regions), size=size, replace=len(regions) < size))
                    add(obj, k, changed, {**info, "absent": True},
                        [(int(c), 0) for c in members], ious, "-absent")
    return out


def subsample_pairs(samples: list[Sample], size: int | None, seed: int = 0,
                    split: str = "") -> list[Sample]:
    """Keep `size` samples (rounded down to whole positive/negative pairs), drawn by pair, so the
    classes stay balanced. Fewer available than asked: keep all, with a warning."""
    if size is None:
        return samples
    pairs: dict[tuple, list[Sample]] = {}
    for s in samples:
        pairs.setdefault(s.pair, []).append(s)
    keys = sorted(pairs)
    want = size // 2
    if want > len(keys):
        warnings.warn(f"{split or 'split'}: {size} samples asked for, only {2 * len(keys)} "
                      f"available; using all of them (generate more images for the full size)",
                      stacklevel=2)
        return samples
    rng = np.random.default_rng(stable_seed(seed, split, "subsample"))
    chosen = {keys[i] for i in rng.choice(len(keys), size=want, replace=False)}
    return [s for s in samples if s.pair in chosen]
