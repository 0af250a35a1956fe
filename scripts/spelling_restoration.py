"""How many typo'd instructions the spelling fix gives back exactly, with no model involved:
the instructions of a split, each given 1-2 character edits in 1-2 content words by the same
function as the typo sets (core_model/data/noise.py), then mended against a checkpoint's
lexicon. Choose a mending rule on a validation split here, not on the test typo sets.

    python scripts/spelling_restoration.py --checkpoint core_model/demo_model \
        --data data/demo/tabletop data/demo/room --split validation --seeds 0 1
"""

from __future__ import annotations

import argparse

import numpy as np

from core_model.data.formats import read_split
from core_model.data.noise import typo_instruction
from core_model.data.spelling import SpellingFix
from core_model.model.checkpoint import resolve_checkpoint
from core_model.model.tokenizer import InstructionTokenizer


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--data", nargs="+", required=True)
    p.add_argument("--split", default="validation")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = p.parse_args()
    fix = SpellingFix.of_checkpoint(resolve_checkpoint(args.checkpoint),
                                    InstructionTokenizer().whole_words())
    if fix is None:
        raise SystemExit(f"{args.checkpoint} has no lexicon: write one with `tdu data lexicon`")
    texts = [text for folder in args.data for record in read_split(folder, args.split).records
             for obj in record.objects for text in obj.instructions]
    for seed in args.seeds:
        rng = np.random.default_rng(seed)
        typed = [typo_instruction(text, rng)[0] for text in texts]
        back = sum(fix.correct(t)[0].split() == clean.split()
                   for t, clean in zip(typed, texts, strict=True))
        print(f"seed {seed}: {back} of {len(texts)} instructions given back exactly "
              f"({100 * back / len(texts):.1f} %)")


if __name__ == "__main__":
    main()
