"""Why the best box is wrong: each top-1 failure of a `tdu eval` top-1 file sorted by what the
model picked instead, and top-1 per relation kind with how often the anchor itself was picked.

    tdu eval --checkpoint CK --data DIR --split test --size all --no-boxes --top1-out top1.jsonl
    python scripts/top1_failures.py --top1 top1.jsonl --data DIR

What the pick was, in this order: no detector region covers the target (IoU >= 0.5); a region
overlapping the target (IoU > 0.1); a region of no object; an object of the target's kind and
colour (a look-alike), of its kind, of its colour, or another.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

from core_model.data.boxes import iou_matrix
from core_model.data.dataset import detect_regions
from core_model.data.formats import read_split
from core_model.data.samples import region_owners
from core_model.scoring.referring import ReferringScene, read_scenes

WHY = ("no region of the target", "overlaps the target", "no object", "look-alike",
       "same kind", "same colour", "other")


def why_wrong(scene: ReferringScene, record, regions, owners) -> str:
    """What the wrong best region of `scene` is, one of WHY (`owners`: `region_owners` of
    the regions)."""
    target = next(o for o in record.objects if o.index == scene.object_index)
    best = scene.detector.best[0]
    overlap = iou_matrix(regions, target.box_xyxy[None])[:, 0]
    if overlap.max() < 0.5:
        return WHY[0]
    if overlap[best] > 0.1:
        return WHY[1]
    owner = owners[best]
    if owner < 0:
        return WHY[2]
    picked = record.objects[owner]
    kind = picked.extra.get("kind") == target.extra.get("kind")
    colour = ((picked.extra.get("attributes") or {}).get("colour")
              == (target.extra.get("attributes") or {}).get("colour"))
    return WHY[3] if kind and colour else WHY[4] if kind else WHY[5] if colour else WHY[6]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--top1", type=Path, required=True, help="a top-1 file of `tdu eval`")
    p.add_argument("--data", type=Path, required=True, help="the generated folder it scored")
    p.add_argument("--split", default="test")
    p.add_argument("--data-seed", type=int, default=0, help="as given to `tdu eval`")
    args = p.parse_args()
    records = {r.image_file: r for r in read_split(args.data, args.split).records}
    regions = {name: detect_regions(r, args.data_seed)[0] for name, r in records.items()}
    owners = {name: region_owners(records[name], boxes) for name, boxes in regions.items()}
    why: dict[str, Counter] = {"no context needed": Counter(), "needs context": Counter()}
    instructions, kinds, wrong, anchor = Counter(), Counter(), Counter(), Counter()
    for s in read_scenes(args.top1):
        group = "needs context" if s.info.get("needs_context") else "no context needed"
        instructions[group] += 1
        relation = s.info.get("relation")
        kind = relation["type"] if relation else "location" if s.info.get("location") else None
        if group == "needs context" and kind:
            kinds[kind] += 1
        if s.detector.right:
            continue
        record = records[s.image_file]
        why[group][why_wrong(s, record, regions[s.image_file], owners[s.image_file])] += 1
        if group == "needs context" and kind:
            wrong[kind] += 1
            owner = owners[s.image_file][s.detector.best[0]]
            if relation and owner >= 0 and \
                    record.objects[owner].index in relation.get("anchors", []):
                anchor[kind] += 1
    for group, counts in why.items():
        print(f"{group}: {instructions[group]} instructions, {sum(counts.values())} wrong: "
              + ", ".join(f"{k} {counts[k]}" for k in WHY if counts[k]))
    print("\n| needs context, by kind | n | top-1 [%] | wrong | the anchor picked |")
    print("|---|---|---|---|---|")
    for kind, n in kinds.most_common():
        print(f"| {kind} | {n} | {100 * (1 - wrong[kind] / n):.1f} | {wrong[kind]} | "
              f"{anchor[kind]} |")


if __name__ == "__main__":
    main()
