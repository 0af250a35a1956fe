"""The fine-tuning recipe's settings: Table I of the paper plus tdu's own switches.

Each field's help is its `tdu train` flag's help (core_model/training/setting.py), so a new
setting is one field here.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..data.samples import ABSENT_REGIONS
from ..model.backbone import BACKBONE_HELP
from .setting import setting
from .uniter_init import parse_layers

SELECTIONS = ("pair", "top1")


def parse_sizes(text: str | None) -> dict[str, int | str | None]:
    """"paper", "all", or train,validation,test counts such as 4000,400,400."""
    if text in (None, "paper"):
        return {"train": "paper", "validation": "paper", "test": "paper"}
    if text == "all":
        return {"train": None, "validation": None, "test": None}
    parts = text.split(",")
    if len(parts) != 3:
        raise ValueError(f"--sizes wants 'paper', 'all' or three counts TRAIN,VAL,TEST; got {text}")
    return dict(zip(("train", "validation", "test"), map(int, parts), strict=True))


@dataclass
class TrainConfig:
    """Table I of the paper; warm-up and clipping as UNITER's fine-tuning configs (its
    referring-expression run clips at 2.0 and warms up for 1.5k of its 24k steps)."""

    steps: int = setting(20_000, "optimizer steps")
    batch_size: int = setting(8, "samples per step, over all processes")
    lr: float = setting(8e-5, "peak learning rate")
    betas: tuple[float, float] = setting((0.9, 0.98), "AdamW's betas (--beta1, --beta2)",
                                         flag=None)
    eps: float = setting(1e-6, "AdamW's epsilon", flag=None)
    weight_decay: float = setting(0.01, "AdamW's weight decay (not on biases and LayerNorms)")
    warmup: float = setting(0.1, "fraction of the steps")
    clip: float = setting(2.0, "gradient norm clip")
    eval_every: int = setting(2_000, "evaluate validation and test every this many steps")
    log_every: int = setting(50, "write a metrics line every this many steps")
    seed: int = setting(0, "seed of the weights, the batch order and dropout")
    precision: str = setting("auto", "auto (bf16 autocast where native), float32 or bfloat16 "
                             "(--dtype); runs saved before `auto` say bf16 or fp32", flag=None)
    bucket_pool: int = setting(16, "batches are cut from pools of this many, sorted by regions "
                               "and word pieces, so they pad less (0: off)")
    freeze_region_encoder: bool = setting(False, "train the transformer only (ablation (i) of "
                                          "Table II)")
    per_image: int = setting(4, "samples of one image kept together in a batch")
    sizes: dict[str, int | str | None] = setting(
        help="samples per split: paper, all, or TRAIN,VAL,TEST", factory=lambda: parse_sizes(
            "paper"), parse=parse_sizes)
    context_fraction: float = setting(1.0, "share of each image's regions given as context "
                                      "(0.5: ablation iii)")
    hard_negatives: float = setting(0.0, "chance that a training pair's negative is another "
                                    "object of the target's kind, where the data names kinds "
                                    "(default 0: uniform)")
    place_swaps: float = setting(0.0, "chance that a training pair's negative is the target "
                                 "itself under the instruction with another box named "
                                 "(generated tabletop data; default 0)")
    listwise: float = setting(0.0, "weight of the listwise loss (the target against its "
                              "scene's other candidates, core_model/training/listwise.py); > 0 "
                              "trains on groups of --group-size candidates per instruction "
                              "instead of pairs (default 0: the paper's pairs)")
    group_size: int = setting(8, "candidates per instruction in a listwise group: the target "
                              "and negatives, up to half on objects of its kind")
    instruction_noise: float = setting(0.0, "with --listwise: chance that a training "
                                       "instruction gets a typo, a dropped or swapped word, a "
                                       "synonym or a terse rewrite (core_model/data/noise.py)")
    absent: float = setting(0.0, "with --listwise: chance per training instruction of an "
                            "extra all-negative group, the instruction naming a kind or colour "
                            "the scene lacks")
    absent_regions: str = setting("random", "with --absent: the extra group's regions drawn "
                                  "uniformly (random) or the instruction's own group (group: "
                                  "the target and its look-alikes, now all negative)",
                                  choices=ABSENT_REGIONS)
    place_aux: float = setting(0.0, "weight of an auxiliary loss naming, from the target token, "
                               "the place the instruction names and the place the candidate "
                               "lies in; teaches box words the match loss alone does not "
                               "(generated data; default 0)")
    relation_aux: float = setting(0.0, "weight of an auxiliary loss naming, from the target "
                                  "token, the relation the instruction names and whether the "
                                  "candidate stands in each (left of its anchor, the leftmost "
                                  "of its look-alikes, ...); generated data; default 0")
    attention_aux: float = setting(0.0, "weight of an auxiliary loss pulling one head of the "
                                   "target token's last-layer attention (the model's pointer, "
                                   "--set pointer=D, where it has one) onto the regions of "
                                   "what its relation compares (the anchor of \"left of the "
                                   "can\", an extreme's look-alikes); generated data; default 0")
    attention_hold: float = setting(0.0, "with --attention-aux: weight of a term keeping that "
                                    "head's attention where the --init model put it on the "
                                    "instructions the loss does not supervise (KL to the --init "
                                    "model's; one more forward pass a step); default 0")
    geometry_lr_scale: float = setting(1.0, "learning-rate multiplier for the geometry bias "
                                       "(--set geometry_bias=true), which starts at zero when "
                                       "grown on an --init without it")
    select: str | None = setting(None, "which validation figure picks OUT/best: pair (the "
                                 "paper's per-pair accuracy) or top1 (is the best box over each "
                                 "validation scene's detector regions the target; scores every "
                                 "scene, so evaluations take longer). Default: pair, or what a "
                                 "resumed run used; may change on --resume",
                                 choices=SELECTIONS)
    data_seed: int = setting(0, "seed of the simulated detector and the negative draw")
    features_dir: str | None = setting(None, "folder of per-image .npz region features",
                                       flag="--features")
    init: str | None = setting(None, "a run (pretraining or fine-tuning) or a checkpoint to "
                               "start from")
    region_encoder_init: str | None = setting(
        None, "take the region CNN from this run or checkpoint (e.g. a detector trained with "
        "`tdu pretrain --mix rac:1` on this domain)", flag="--region-encoder", metavar="RUN")
    backbone: str | None = setting(None, BACKBONE_HELP, metavar="DIR")
    backbone_trainable: bool = setting(False, "train the backbone's last stage too (each step "
                                       "reads the images)")
    init_uniter: str | None = setting(None, "a UNITER state dict (ChenRocks/UNITER layout): the "
                                      "embeddings and layers start from it; every key is "
                                      "reported in OUT/uniter_init.txt", metavar="FILE")
    uniter_layers: list[int] | None = setting(None, "with --init-uniter: which of its layers "
                                              "fill ours (default: the first)", flag="--layers",
                                              metavar="0,1", parse=parse_layers)
