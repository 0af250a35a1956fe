"""`tdu train`: fine-tune with the paper's recipe; `--seeds N` reports mean +- std like Table II."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from dataclasses import replace
from pathlib import Path

from ..model.backbone import BACKBONE_HELP
from ..model.config import make_config
from ..runtime.precision import add_dtype_argument
from ..training.train import seeds_summary, train
from ..training.train_config import TrainConfig, parse_sizes
from ..training.uniter_init import parse_layers


def parse_overrides(items: list[str]) -> dict:
    """--set key=value for model config fields; values are read as JSON when they parse."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set wants key=value, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = TrainConfig()
    p.add_argument("--data", required=True, help="PFN-PIC-layout folder (real or `tdu synth`)")
    p.add_argument("--config", default="paper", help="paper, demo or a JSON file")
    p.add_argument("--out", required=True, help="run folder")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a model config field, e.g. --set num_layers=4")
    p.add_argument("--steps", type=int, default=d.steps)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--beta1", type=float, default=d.betas[0])
    p.add_argument("--beta2", type=float, default=d.betas[1])
    p.add_argument("--weight-decay", type=float, default=d.weight_decay)
    p.add_argument("--warmup", type=float, default=d.warmup, help="fraction of the steps")
    p.add_argument("--clip", type=float, default=d.clip, help="gradient norm clip")
    p.add_argument("--dropout", type=float, default=None, help="hidden and attention dropout")
    p.add_argument("--eval-every", type=int, default=d.eval_every)
    p.add_argument("--log-every", type=int, default=d.log_every)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--seeds", type=int, default=1, help="train N seeds (seed, seed+1, ...)")
    p.add_argument("--data-seed", type=int, default=d.data_seed,
                   help="seed of the simulated detector and the negative draw")
    add_dtype_argument(p)
    p.add_argument("--bucket-pool", type=int, default=d.bucket_pool,
                   help="batches are cut from pools of this many, sorted by regions and word "
                        "pieces, so they pad less (0: off)")
    p.add_argument("--freeze-region-encoder", action="store_true",
                   help="train the transformer only (ablation (i) of Table II)")
    p.add_argument("--per-image", type=int, default=d.per_image,
                   help="samples of one image kept together in a batch")
    p.add_argument("--sizes", default="paper",
                   help="samples per split: paper, all, or TRAIN,VAL,TEST")
    p.add_argument("--context-fraction", type=float, default=d.context_fraction,
                   help="share of each image's regions given as context (0.5: ablation iii)")
    p.add_argument("--place-aux", type=float, default=d.place_aux,
                   help="weight of an auxiliary loss naming, from the target token, the place "
                        "the instruction names and the place the candidate lies in; teaches "
                        "box words the match loss alone does not (generated data; default 0)")
    p.add_argument("--hard-negatives", type=float, default=d.hard_negatives,
                   help="chance that a training pair's negative is another object of the "
                        "target's kind, where the data names kinds (default 0: uniform)")
    p.add_argument("--place-swaps", type=float, default=d.place_swaps,
                   help="chance that a training pair's negative is the target itself under the "
                        "instruction with another box named (generated tabletop data; default 0)")
    p.add_argument("--geometry-lr-scale", type=float, default=d.geometry_lr_scale,
                   help="learning-rate multiplier for the geometry bias (--set geometry_bias=true),"
                        " which starts at zero when grown on an --init without it")
    p.add_argument("--features", default=None, help="folder of per-image .npz region features")
    p.add_argument("--backbone", default=None, metavar="DIR", help=BACKBONE_HELP)
    p.add_argument("--backbone-trainable", action="store_true",
                   help="train the backbone's last stage too (each step reads the images)")
    p.add_argument("--init", default=None, help="pretraining run or checkpoint to start from")
    p.add_argument("--init-uniter", default=None, metavar="FILE",
                   help="a UNITER state dict (ChenRocks/UNITER layout): the embeddings and "
                        "layers start from it; every key is reported in OUT/uniter_init.txt")
    p.add_argument("--layers", default=None, metavar="0,1",
                   help="with --init-uniter: which of its layers fill ours (default: the first)")
    p.add_argument("--region-encoder", default=None, metavar="RUN",
                   help="take the region CNN from this run or checkpoint (e.g. a detector "
                        "trained with `tdu pretrain --mix rac:1` on this domain)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    p.add_argument("--stop-at", type=int, default=None,
                   help="leave after this step, resumable with --resume")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads (default: torch's choice; 1 is faster on a busy machine)")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    if args.threads:
        import torch
        torch.set_num_threads(args.threads)
    overrides = parse_overrides(args.set)
    if args.dropout is not None:
        overrides.update(dropout=args.dropout, attention_dropout=args.dropout)
    model_config = make_config(args.config, **overrides)
    cfg = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr,
                      betas=(args.beta1, args.beta2), weight_decay=args.weight_decay,
                      warmup=args.warmup, clip=args.clip, eval_every=args.eval_every,
                      log_every=args.log_every, seed=args.seed, precision=args.dtype,
                      freeze_region_encoder=args.freeze_region_encoder, per_image=args.per_image,
                      bucket_pool=args.bucket_pool,
                      sizes=parse_sizes(args.sizes), data_seed=args.data_seed,
                      context_fraction=args.context_fraction,
                      hard_negatives=args.hard_negatives, place_swaps=args.place_swaps,
                      place_aux=args.place_aux,
                      geometry_lr_scale=args.geometry_lr_scale, features_dir=args.features,
                      init=args.init, region_encoder_init=args.region_encoder,
                      backbone=args.backbone, backbone_trainable=args.backbone_trainable,
                      init_uniter=args.init_uniter, uniter_layers=parse_layers(args.layers))
    if args.layers and not args.init_uniter:
        raise ValueError("--layers chooses UNITER layers: it goes with --init-uniter FILE")
    if args.seeds == 1:
        summary = train(args.data, args.out, model_config, cfg, resume=args.resume,
                        progress=not args.no_progress, stop_at=args.stop_at,
                        command="tdu " + shlex.join(sys.argv[1:]))
        print(json.dumps(summary, indent=2))
        return 0
    summaries = []
    for k in range(args.seeds):
        seed_cfg = replace(cfg, seed=args.seed + k)
        folder = Path(args.out) / f"seed{args.seed + k}"
        resume = args.resume and (folder / "latest").is_dir()
        summaries.append(train(args.data, folder, model_config, seed_cfg, resume=resume,
                               progress=not args.no_progress))
    result = seeds_summary(summaries)
    (Path(args.out) / "seeds.json").write_text(json.dumps(result, indent=2))
    print(f"test accuracy over {result['seeds']} seeds: {100 * result['test_accuracy_mean']:.1f}"
          f" +- {100 * result['test_accuracy_std']:.1f} %")
    return 0
