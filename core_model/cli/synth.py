"""`tdu synth`: write a synthetic PFN-PIC-like (tabletop) or WRS-like (room) benchmark."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--domain", required=True, choices=("tabletop", "room"),
                        help="tabletop: four bins seen from above (PFN-PIC); room: furniture "
                             "seen from the side (WRS-UniALT)")
    parser.add_argument("--out", required=True, type=Path, help="folder to write (new or empty)")
    parser.add_argument("--images", required=True, type=int, help="how many images")
    parser.add_argument("--seed", type=int, default=0, help="same seed, same bytes (default 0)")
    parser.add_argument("--split-fractions", default="0.86,0.07,0.07",
                        help="train,validation,test shares of the images (default "
                             "0.86,0.07,0.07)")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes to draw with (output is the same for any number)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an earlier `tdu synth` output in --out")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from ..data.synth import SynthError, generate
    try:
        s = generate(args.domain, args.out, args.images, args.seed, args.split_fractions,
                     workers=args.workers, overwrite=args.overwrite, progress=not args.quiet)
    except SynthError as exc:
        print(f"tdu synth: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {s['images']} {s['domain']} images to {s['out']} in {s['seconds']:.1f} s "
          f"({1000 * s['seconds'] / s['images']:.0f} ms per image)")
    print(f"  splits {s['splits']}; {s['objects']} objects, {s['instructions']} instructions")
    print(f"  needs context {100 * s['needs_context_share']:.1f} %; planted "
          f"{100 * s['planted_share']:.1f} % {s['planted']}")
    return 0
