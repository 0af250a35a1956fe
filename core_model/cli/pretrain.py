"""`tdu pretrain`: UNITER's MLM, MRM (MRFR + MRC-kl) and ITM with OT alignment."""

from __future__ import annotations

import argparse
import json
import shlex
import sys

from ..model.backbone import BACKBONE_HELP
from ..model.config import make_config
from ..runtime.precision import add_dtype_argument
from ..training.pretrain import TASKS, PretrainConfig, pretrain
from .train import parse_overrides


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = PretrainConfig()
    p.add_argument("--data", nargs="+", required=True,
                   help="PFN-PIC-layout folders; their train splits form the corpus (keep the "
                        "fine-tuning test images out of it)")
    p.add_argument("--config", default="paper", help="paper, demo or a JSON file")
    p.add_argument("--out", required=True, help="run folder; RUN/backbone is what --init reads")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--warmup", type=float, default=d.warmup)
    p.add_argument("--mix", default=",".join(f"{k}:{v:g}" for k, v in d.mix.items()),
                   help="task mixing ratios, e.g. itm:2,mlm:2,mrfr:1,mrc:1")
    p.add_argument("--itm-hard-negatives", type=float, default=d.itm_hard_negatives)
    p.add_argument("--itm-object-negatives", action="store_true",
                   help="same-image ITM negatives lie on another object, not on background")
    p.add_argument("--ot-weight", type=float, default=d.ot_weight)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--data-seed", type=int, default=d.data_seed)
    add_dtype_argument(p)
    p.add_argument("--save-every", type=int, default=d.save_every)
    p.add_argument("--init", default=None, help="run or checkpoint to start from")
    p.add_argument("--region-encoder", default=None, metavar="RUN",
                   help="take only the region CNN from this run or checkpoint (e.g. a detector "
                        "under a transformer with another number of layers)")
    p.add_argument("--freeze-region-encoder", action="store_true",
                   help="keep the region CNN fixed (e.g. a detector from an earlier run)")
    p.add_argument("--backbone", default=None, metavar="DIR",
                   help=BACKBONE_HELP + " (frozen in pretraining)")
    p.add_argument("--augment", action="store_true",
                   help="rac: flip, shift, scale and brighten each crop at random, so the "
                        "region CNN generalises beyond the training crops")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--stop-at", type=int, default=None)
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--no-progress", action="store_true")


def parse_mix(text: str) -> dict[str, float]:
    mix = {}
    for part in text.split(","):
        name, _, weight = part.partition(":")
        if name not in TASKS or not weight:
            raise SystemExit(f"--mix wants task:weight pairs over {', '.join(TASKS)}; got {part!r}")
        mix[name] = float(weight)
    return mix


def run(args: argparse.Namespace) -> int:
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    model_config = make_config(args.config, **parse_overrides(args.set))
    cfg = PretrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                         warmup=args.warmup, mix=parse_mix(args.mix),
                         itm_hard_negatives=args.itm_hard_negatives,
                         itm_object_negatives=args.itm_object_negatives, ot_weight=args.ot_weight,
                         seed=args.seed, data_seed=args.data_seed, precision=args.dtype,
                         save_every=args.save_every, init=args.init,
                         region_encoder_init=args.region_encoder,
                         freeze_region_encoder=args.freeze_region_encoder,
                         augment=args.augment, backbone=args.backbone)
    summary = pretrain(args.data, args.out, model_config, cfg, resume=args.resume,
                       progress=not args.no_progress, stop_at=args.stop_at,
                       command="tdu " + shlex.join(sys.argv[1:]))
    print(json.dumps(summary, indent=2))
    return 0
