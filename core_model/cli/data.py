"""`tdu data check DIR`: what the loader sees in a dataset folder, and every problem in it;
`tdu data merge`, `tdu data perturb` (robustness sets, core_model/data/perturb.py) and
`tdu data lexicon` (the words a checkpoint mends typos to, core_model/data/spelling.py)."""

from __future__ import annotations

import argparse
import sys

from ..data.formats import read_split
from ..data.perturb import PERTURB_KINDS
from ..data.pfnpic import SPLITS, DatasetError, Problem
from ..data.spelling import (
    MIN_COUNT,
    LexiconError,
    frequent_words,
    instruction_words,
    write_lexicon,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="count images, objects and instructions per split and "
                           "list every problem; exit code 1 if there is any")
    check.add_argument("root", help="folder with en.train.jsonl, en.validation.jsonl, image_file/")
    check.add_argument("--val-images", type=int, default=20,
                       help="images of en.train.jsonl held out for validation when the folder "
                       "has no en.test.jsonl (default: 20)")
    check.add_argument("--seed", type=int, default=0, help="seed of that hold-out (default: 0)")
    check.add_argument("--decode", action="store_true",
                       help="decode every image, not only its header (slower)")
    merge = sub.add_parser("merge", help="merge dataset folders into one (image names are "
                           "prefixed with their folder's name), e.g. tabletop + room")
    merge.add_argument("sources", nargs="+", help="PFN-PIC-layout folders")
    merge.add_argument("--out", required=True)
    merge.add_argument("--overwrite", action="store_true")
    perturb = sub.add_parser("perturb", help="a robustness set: one split with its "
                             "instructions changed (typo, paraphrase, absent object) or "
                             "filtered (relation: look-alikes only words separate), for "
                             "`tdu eval`; kept out of training")
    perturb.add_argument("root", help="a generated or PFN-PIC-layout folder")
    perturb.add_argument("--kind", required=True, choices=PERTURB_KINDS)
    perturb.add_argument("--split", default="test", choices=SPLITS)
    perturb.add_argument("--seed", type=int, default=0, help="seed of the edits (default: 0)")
    perturb.add_argument("--out", required=True)
    perturb.add_argument("--overwrite", action="store_true")
    lexicon = sub.add_parser("lexicon", help="write CHECKPOINT/lexicon.json: the words of the "
                             "training instructions, which `tdu eval`, the viewer and "
                             "recordings mend typos to")
    lexicon.add_argument("root", help="the folder the checkpoint was trained on")
    lexicon.add_argument("--checkpoint", required=True, help="checkpoint folder")
    lexicon.add_argument("--min-count", type=int, default=MIN_COUNT,
                         help=f"keep words seen this often (default {MIN_COUNT}: rarer ones "
                              f"are mostly typos the generator planted)")


def run(args: argparse.Namespace) -> int:
    if args.data_command == "lexicon":
        return write_checkpoint_lexicon(args.root, args.checkpoint, args.min_count)
    if args.data_command == "perturb":
        from ..data.perturb import perturb_split
        try:
            summary = perturb_split(args.root, args.out, args.kind, args.split, args.seed,
                                    args.overwrite)
        except (DatasetError, FileExistsError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {args.out}: {args.kind} set of {args.split}, "
              f"{summary['instructions_out']} of {summary['instructions_in']} instructions "
              f"over {summary['images']} images")
        return 0
    if args.data_command == "merge":
        from ..data.merge import merge_datasets
        summary = merge_datasets(args.sources, args.out, overwrite=args.overwrite)
        print(f"wrote {args.out}: {summary['images']} images from "
              f"{', '.join(c['name'] for c in summary['components'])}")
        return 0
    try:
        splits = [read_split(args.root, s, val_images=args.val_images, seed=args.seed,
                             decode=args.decode) for s in SPLITS]
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    problems: list[Problem] = []
    owner: dict[str, str] = {}
    for split in splits:
        print(f"{split.name:10s} {len(split.records):6d} images {split.num_objects:7d} objects "
              f"{split.num_instructions:7d} instructions  from {split.source}")
        problems += split.problems
        for r in split.records:
            if r.image_file in owner:
                file, line = r.source.rsplit(":", 1)
                problems.append(Problem(file, int(line), f"image {r.image_file} is also in the "
                                        f"{owner[r.image_file]} split", image_file=r.image_file))
            owner.setdefault(r.image_file, split.name)
    for p in problems:
        print(p)
    print(f"{len(problems)} problems" if problems else "no problems")
    return 1 if problems else 0


def write_checkpoint_lexicon(root: str, checkpoint: str, min_count: int) -> int:
    from ..model.checkpoint import CheckpointError, resolve_checkpoint
    try:
        folder = resolve_checkpoint(checkpoint)
        train = read_split(root, "train")
        counts = instruction_words(train.records)
        words = frequent_words(counts, f"{root} train", min_count)
        path = write_lexicon(folder, words, f"{root} train", min_count)
    except (DatasetError, CheckpointError, LexiconError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}: {len(words)} of {len(counts)} words of {train.num_instructions} "
          f"training instructions (seen {min_count} times or more)")
    return 0
