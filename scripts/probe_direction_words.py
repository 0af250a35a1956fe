"""Does a model read the direction word of an extreme or a relation? Each instruction of a
split whose relation is an extreme or a left/right/above/below relation is scored as written
and with its relation mirrored ("on the far left of" -> "on the far right of", "above" ->
"below"; place names stay); a model that reads the relation picks another box for the mirrored
text (the look-alike on the other side).

    python scripts/probe_direction_words.py --checkpoint A [--checkpoint B] --data D [--limit 200]

Prints, per checkpoint and relation kind, how often the best box stays the same.
"""

from __future__ import annotations

import argparse
import re
from collections import Counter

from core_model import Scorer
from core_model.data.dataset import MLUFIDataset
from core_model.data.synth.grammar import EXTREME_WORDS, RELATION_WORDS

OPPOSITES = (("leftmost", "rightmost"), ("topmost", "bottommost"), ("left_of", "right_of"),
             ("above", "below"))
# the grammar's phrases for each relation, paired with the opposite relation's in order;
# place names ("the upper left box") are left alone, so only the relation changes
MIRROR = {a: b for x, y in OPPOSITES
          for table in (EXTREME_WORDS, RELATION_WORDS) if x in table
          for pa, pb in zip(table[x], table[y], strict=True) for a, b in ((pa, pb), (pb, pa))}
DIRECTIONAL = tuple(k for pair in OPPOSITES for k in pair)


def mirrored(text: str) -> str:
    """The relation's phrase swapped for the opposite relation's, longest phrase first."""
    pattern = re.compile(r"\b(" + "|".join(map(re.escape, sorted(MIRROR, key=len, reverse=True)))
                         + r")\b", re.IGNORECASE)
    return pattern.sub(lambda m: MIRROR[m.group(0).lower()], text)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--limit", type=int, default=200, help="instructions at most")
    args = p.parse_args()
    for checkpoint in args.checkpoint:
        scorer = Scorer.from_checkpoint(checkpoint)
        ds = MLUFIDataset(args.data, args.split, scorer.model.config, scorer.tokenizer,
                          size=None, progress=False)
        picked = [s for s in ds.samples if s.label == 1
                  and (s.info.get("relation") or {}).get("type") in DIRECTIONAL][:args.limit]
        same, total = Counter(), Counter()
        prepared = {}
        for s in picked:
            if s.image_file not in prepared:
                prepared = {s.image_file: scorer.prepare(ds.scene(s.image_file))}
            scene = prepared[s.image_file]
            kind = s.info["relation"]["type"]
            a = scorer.score(scene, s.instruction).probs.argmax()
            b = scorer.score(scene, mirrored(s.instruction)).probs.argmax()
            same[kind] += int(a == b)
            total[kind] += 1
        cells = ", ".join(f"{k} {same[k]}/{total[k]}" for k in sorted(total))
        print(f"{checkpoint}: best box unchanged under mirrored direction words "
              f"{sum(same.values())}/{sum(total.values())} ({cells})")


if __name__ == "__main__":
    main()
