"""UNITER pretraining for Target-dependent UNITER: MLM, MRM (feature regression and soft-label
classification), ITM with word-region alignment by optimal transport (ipot.py), and RAC.

RAC (region attribute classification) stands in for what the paper's Faster R-CNN learnt before
UNITER ever saw it: Visual Genome's object and attribute classes. It trains the region encoder to
tell each region's kind and colour (soft labels from its overlap with the annotated objects).

Conditional masking: a step masks one modality only. Each step draws one task by mixing ratio.
The backbone is saved as an ordinary checkpoint (RUN/backbone) whose two-way head is the ITM
head, so `tdu train --init RUN` starts fine-tuning from it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from ..data.boxes import iou_matrix
from ..data.dataset import ImageRegions, detect_regions, image_regions
from ..data.formats import read_split
from ..data.samples import label_regions, stable_seed
from ..model.backbone import BACKBONE_HELP, VisionBackbone, open_backbone, with_backbone
from ..model.batching import pad_ids, pad_index
from ..model.checkpoint import (
    BACKBONE_DIR,
    CheckpointError,
    drop_records_after,
    load_checkpoint,
    load_training_state,
    save_checkpoint,
)
from ..model.config import ModelConfig
from ..model.model import Batch, TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer
from ..runtime.precision import autocast
from .ipot import ot_distance
from .optimizer import learning_rate, make_optimizer
from .setting import setting
from .start import start_weights

TASKS = ("itm", "mlm", "mrfr", "mrc", "rac")
THUMBNAIL = 6   # MRFR target for crops: the region's 6x6 colour thumbnail (108 values)


def parse_mix(text: str) -> dict[str, float]:
    """"itm:2,mlm:2" -> {"itm": 2.0, "mlm": 2.0}: tasks and their mixing ratios."""
    mix = {}
    for part in text.split(","):
        name, _, weight = part.partition(":")
        if name not in TASKS or not weight:
            raise SystemExit(f"--mix wants task:weight pairs over {', '.join(TASKS)}; got {part!r}")
        mix[name] = float(weight)
    return mix


@dataclass
class PretrainConfig:
    """UNITER's pretraining recipe at tdu's scale; each field's help is its `tdu pretrain` flag's
    (core_model/training/setting.py)."""

    steps: int = setting(20_000, "optimizer steps")
    batch_size: int = setting(32, "image-text pairs per step")
    lr: float = setting(5e-4, "peak learning rate")
    betas: tuple[float, float] = setting((0.9, 0.98), "AdamW's betas", flag=None)
    eps: float = setting(1e-6, "AdamW's epsilon", flag=None)
    weight_decay: float = setting(0.01, "AdamW's weight decay", flag=None)
    warmup: float = setting(0.1, "fraction of the steps")
    clip: float = setting(2.0, "gradient norm clip", flag=None)
    mix: dict[str, float] = setting(
        help="task mixing ratios, e.g. itm:2,mlm:2,mrfr:1,mrc:1", parse=parse_mix,
        factory=lambda: {"itm": 2.0, "mlm": 2.0, "mrfr": 1.0, "mrc": 1.0, "rac": 2.0})
    mask_prob: float = setting(0.15, "chance that MLM, MRFR and MRC mask a piece or a region",
                               flag=None)
    itm_hard_negatives: float = setting(0.5, "share of ITM negatives that are another region of "
                                        "the same image (the fine-tuning task); the rest swap "
                                        "images")
    itm_object_negatives: bool = setting(False, "same-image ITM negatives lie on another object, "
                                         "not on background")
    ot_weight: float = setting(0.1, "weight of ITM's word-region alignment by optimal transport")
    seed: int = setting(0, "seed of the weights and of each step's task, pairs and masks")
    data_seed: int = setting(0, "seed of the simulated detector and the scene descriptions' "
                             "regions")
    precision: str = setting("auto", "--dtype (core_model/runtime/precision.py); older runs: "
                             "bf16, fp32", flag=None)
    log_every: int = setting(50, "write a metrics line every this many steps", flag=None)
    save_every: int = setting(1_000, "save RUN/backbone and RUN/latest.pt every this many steps")
    init: str | None = setting(None, "run or checkpoint to start from")
    region_encoder_init: str | None = setting(
        None, "take only the region CNN from this run or checkpoint (e.g. a detector under a "
        "transformer with another number of layers)", flag="--region-encoder", metavar="RUN")
    freeze_region_encoder: bool = setting(False, "keep the region CNN fixed (e.g. a detector "
                                          "from an earlier run)")
    augment: bool = setting(False, "rac: flip, shift, scale and brighten each crop at random, so "
                            "the region CNN generalises beyond the training crops")
    backbone: str | None = setting(None, BACKBONE_HELP + " (frozen in pretraining)",
                                   metavar="DIR")


@dataclass
class Pair:
    image: str        # key into the corpus' images
    text: list[int]   # word-piece ids
    target: int       # the referred region (or a region of the described scene)
    referred: bool = True  # an instruction about `target`, not a description of the scene


class PretrainCorpus:
    """Image-text pairs from the train split of one or more folders: every instruction with its
    referred region, and every scene description with a region of that scene."""

    def __init__(self, roots: list[str | Path], config: ModelConfig,
                 tokenizer: InstructionTokenizer, *, seed: int = 0, progress: bool = True,
                 split: str = "train", backbone: VisionBackbone | None = None):
        from ..data.synth.catalog import COLOURS, KINDS
        self.kinds = ("background",) + tuple(KINDS)
        self.colours = ("none",) + tuple(COLOURS)
        self.images: dict[str, ImageRegions] = {}
        self.soft_labels: dict[str, np.ndarray] = {}
        self.colour_labels: dict[str, np.ndarray] = {}
        self.thumbnails: dict[str, np.ndarray] = {}
        self.pairs: list[Pair] = []
        rng = np.random.default_rng(stable_seed(seed, "corpus"))
        for r, root in enumerate(roots):
            records = read_split(root, split).records
            for record in tqdm(records, desc=f"corpus {Path(root).name}", disable=not progress,
                               leave=False):
                key = f"{r}/{record.image_file}"
                boxes, conf, features = detect_regions(record, seed)
                regions = image_regions(record, boxes, conf, features, config, backbone)
                self.images[key] = regions
                self.soft_labels[key] = soft_labels(record, boxes, self.kinds,
                                                    lambda o: o.extra.get("kind"))
                self.colour_labels[key] = soft_labels(
                    record, boxes, self.colours,
                    lambda o: (o.extra.get("attributes") or {}).get("colour"))
                if config.region_features == "cnn":
                    self.thumbnails[key] = thumbnails(regions.inputs)
                for obj in record.objects:
                    positive, _, _ = label_regions(boxes, obj.box_xyxy)
                    if positive is None:
                        continue
                    for text in obj.instructions:
                        self.pairs.append(Pair(key, tokenizer.tokenize(text).ids, positive))
                for text in record.extra.get("descriptions") or []:
                    self.pairs.append(Pair(key, tokenizer.tokenize(text).ids,
                                           int(rng.integers(len(boxes))), referred=False))
        if not self.pairs:
            raise CheckpointError("the pretraining corpus is empty: no train split with "
                                  "instructions in " + ", ".join(map(str, roots)))
        self.keys = sorted(self.images)
        self.mask_id = tokenizer.mask_id
        self.random_ids = tokenizer.random_id_range()


def soft_labels(record, boxes: np.ndarray, classes: tuple[str, ...], value) -> np.ndarray:
    """[K, classes]: each region's IoU with each annotated object, summed per class (`value`
    reads an object's class), the rest on class 0 (background / none)."""
    soft = np.zeros((len(boxes), len(classes)), np.float32)
    if record.objects:
        ious = iou_matrix(boxes, record.gt_boxes)
        for j, obj in enumerate(record.objects):
            if value(obj) in classes:
                soft[:, classes.index(value(obj))] += ious[:, j]
    soft[:, 0] = np.clip(1 - soft[:, 1:].sum(1), 0, 1)
    return soft / soft.sum(1, keepdims=True)


def thumbnails(crops: np.ndarray) -> np.ndarray:
    """[K, 3, S, S] uint8 -> [K, 3 * THUMBNAIL^2] in [-1, 1]: what MRFR regresses for crops."""
    t = torch.from_numpy(crops).float() / 127.5 - 1
    return F.adaptive_avg_pool2d(t, THUMBNAIL).flatten(1).numpy()


class PretrainHeads(nn.Module):
    """MLM (decoder tied to the word table), MRFR (tied to the feature projection when features
    are precomputed), MRC; ITM is the backbone's own two-way head."""

    def __init__(self, backbone: TargetDependentUniter, num_kinds: int, num_colours: int):
        super().__init__()
        cfg = backbone.config
        h = cfg.hidden_size
        word_dim = cfg.word_embedding_dim or h

        def transform(out: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(h, h), nn.GELU(), nn.LayerNorm(h, eps=1e-12),
                                 nn.Linear(h, out))
        self.mlm = transform(word_dim)
        self.mlm_bias = nn.Parameter(torch.zeros(cfg.vocab_size))
        tied = cfg.region_features == "precomputed"
        self.mrfr = transform(h if tied else cfg.backbone["dim"] if cfg.backbone
                              else 3 * THUMBNAIL ** 2)
        self.mrfr_bias = nn.Parameter(torch.zeros(cfg.feature_dim)) if tied else None
        self.mrc = transform(num_kinds)
        self.region_mask = nn.Parameter(torch.zeros(cfg.feature_dim))
        self.rac_kind = nn.Linear(cfg.feature_dim, num_kinds)      # on the region encoder's
        self.rac_colour = nn.Linear(cfg.feature_dim, num_colours)  # output, before any context


class Pretrainer(nn.Module):
    def __init__(self, backbone: TargetDependentUniter, num_kinds: int, num_colours: int):
        super().__init__()
        self.backbone = backbone
        self.heads = PretrainHeads(backbone, num_kinds, num_colours)

    def mlm_logits(self, hidden: torch.Tensor) -> torch.Tensor:
        words = self.backbone.text_embedder.word.weight
        return self.heads.mlm(hidden) @ words.t() + self.heads.mlm_bias

    def mrfr_prediction(self, hidden: torch.Tensor) -> torch.Tensor:
        out = self.heads.mrfr(hidden)
        if self.heads.mrfr_bias is None:
            return out
        return out @ self.backbone.image_embedder.feature.weight + self.heads.mrfr_bias


def mask_tokens(ids: torch.Tensor, mask: torch.Tensor, prob: float, random_range: range,
                mask_id: int, rng: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """BERT masking of text pieces other than [CLS]/[SEP]: (input ids, labels with -1 elsewhere).
    Each sequence gets at least one masked piece; 80 % [MASK], 10 % random, 10 % unchanged."""
    eligible = mask.clone()
    eligible[:, 0] = False
    eligible[torch.arange(len(ids)), mask.sum(1) - 1] = False
    chosen = (torch.rand(ids.shape, generator=rng) < prob) & eligible
    for b in range(len(ids)):
        if not chosen[b].any() and eligible[b].any():
            options = eligible[b].nonzero()[:, 0]
            chosen[b, options[torch.randint(len(options), (1,), generator=rng)]] = True
    labels = torch.where(chosen, ids, torch.full_like(ids, -1))
    roll = torch.rand(ids.shape, generator=rng)
    out = ids.clone()
    out[chosen & (roll < 0.8)] = mask_id
    random_ids = torch.randint(random_range.start, random_range.stop, ids.shape, generator=rng)
    swap = chosen & (roll >= 0.8) & (roll < 0.9)
    out[swap] = random_ids[swap]
    return out, labels


def mask_regions(context_mask: torch.Tensor, prob: float, rng: torch.Generator) -> torch.Tensor:
    """[B, N] bool: context slots chosen for masked region modelling (at least one each)."""
    chosen = (torch.rand(context_mask.shape, generator=rng) < prob) & context_mask
    for b in range(len(chosen)):
        if not chosen[b].any():
            options = context_mask[b].nonzero()[:, 0]
            chosen[b, options[torch.randint(len(options), (1,), generator=rng)]] = True
    return chosen


def pair_batch(corpus: PretrainCorpus, pairs: list[tuple[Pair, str, int]]) -> Batch:
    """(pair, image key, target region) triples as a batch in which no two sequences share a
    region, so masking one sequence's region never touches another's."""
    inputs, locs, targets, contexts = [], [], [], []
    offset = 0
    for _, key, target in pairs:
        regions = corpus.images[key]
        inputs.append(regions.inputs)
        locs.append(regions.loc)
        targets.append(offset + target)
        contexts.append(range(offset, offset + len(regions.boxes)))
        offset += len(regions.boxes)
    ids, text_mask = pad_ids([p.text for p, _, _ in pairs])
    context_index, context_mask = pad_index(contexts)
    return Batch(input_ids=ids, text_mask=text_mask, regions=torch.from_numpy(np.concatenate(inputs)),
                 region_loc=torch.from_numpy(np.concatenate(locs)),
                 target_index=torch.tensor(targets), context_index=context_index,
                 context_mask=context_mask)


def augment_crops(crops: torch.Tensor, gen: torch.Generator, shift: float = 0.1,
                  scale: float = 0.1, brightness: float = 0.1) -> torch.Tensor:
    """uint8 crops [R, 3, S, S] -> float crops (0..255), each flipped left-right with p 0.5,
    shifted and scaled by up to `shift` and `scale` of its side, as a detector's proposals
    jitter, and its brightness scaled by up to `brightness`. Every image's proposals are drawn
    once, so without this the CNN learns each training crop by heart (96 % kind accuracy on
    train, 53 % on test)."""
    n = len(crops)

    def uniform(amount: float) -> torch.Tensor:
        return (torch.rand(n, generator=gen) * 2 - 1) * amount

    flip = torch.where(torch.rand(n, generator=gen) < 0.5, -1.0, 1.0)
    zoom = 1 + uniform(scale)
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0] = zoom * flip
    theta[:, 1, 1] = zoom
    theta[:, 0, 2] = uniform(2 * shift)    # grid coordinates span 2 per side
    theta[:, 1, 2] = uniform(2 * shift)
    grid = F.affine_grid(theta, list(crops.shape), align_corners=False)
    out = F.grid_sample(crops.float(), grid, padding_mode="border", align_corners=False)
    return (out * (1 + uniform(brightness)).view(n, 1, 1, 1)).clamp(0, 255)


def itm_negative(corpus: PretrainCorpus, pair: Pair, cfg: PretrainConfig,
                 rng: np.random.Generator) -> tuple[str, int]:
    """(image, region) that does not match the pair's text. With p itm_hard_negatives, for an
    instruction, a region of its own image away from the target (IoU < 0.3; with
    itm_object_negatives, one on another object); otherwise a region of another image. A
    description matches every region of its scene, so its negatives always swap images."""
    if pair.referred and rng.random() < cfg.itm_hard_negatives:
        boxes = corpus.images[pair.image].boxes
        far = iou_matrix(boxes, boxes[pair.target][None])[:, 0] < 0.3
        if cfg.itm_object_negatives:
            far &= corpus.soft_labels[pair.image][:, 1:].max(1) >= 0.5
        if far.any():
            return pair.image, int(rng.choice(np.flatnonzero(far)))
    other = corpus.keys[int(rng.integers(len(corpus.keys)))]
    while other == pair.image and len(corpus.keys) > 1:
        other = corpus.keys[int(rng.integers(len(corpus.keys)))]
    return other, int(rng.integers(len(corpus.images[other].boxes)))


def task_loss(model: Pretrainer, corpus: PretrainCorpus, task: str, chosen: list[Pair],
              cfg: PretrainConfig, rng: np.random.Generator, gen: torch.Generator) -> torch.Tensor:
    backbone = model.backbone
    if task == "itm":
        triples, labels = [], []
        for p in chosen:
            positive = rng.random() < 0.5
            triples.append((p, p.image, p.target) if positive else
                           (p, *itm_negative(corpus, p, cfg, rng)))
            labels.append(int(positive))
        batch = pair_batch(corpus, triples)
        hidden, key_mask, _, _ = backbone.encode(batch)
        layout = batch.layout
        logits = backbone.head(hidden, layout)
        target = torch.tensor(labels)
        distance = ot_distance(hidden[:, layout.text], hidden[:, layout.image], batch.text_mask,
                               key_mask[:, layout.image])
        sign = torch.where(target == 1, 1.0, -1.0)
        return F.cross_entropy(logits.float(), target) + cfg.ot_weight * (sign * distance).mean()

    if task == "rac":
        keys = sorted({p.image for p in chosen})
        crops = torch.from_numpy(np.concatenate([corpus.images[k].inputs for k in keys]))
        features = backbone.region_encoder(augment_crops(crops, gen) if cfg.augment else crops)
        loss = 0.0
        for head, labels in ((model.heads.rac_kind, corpus.soft_labels),
                             (model.heads.rac_colour, corpus.colour_labels)):
            target = torch.from_numpy(np.concatenate([labels[k] for k in keys]))
            loss = loss + F.kl_div(F.log_softmax(head(features).float(), -1), target,
                                   reduction="batchmean")
        return loss

    batch = pair_batch(corpus, [(p, p.image, p.target) for p in chosen])
    if task == "mlm":
        batch.input_ids, labels = mask_tokens(batch.input_ids, batch.text_mask, cfg.mask_prob,
                                              corpus.random_ids, corpus.mask_id, gen)
        hidden = backbone.encode(batch).hidden
        picked = labels >= 0
        text = hidden[:, batch.layout.text]
        return F.cross_entropy(model.mlm_logits(text[picked]).float(), labels[picked])

    slots = mask_regions(batch.context_mask, cfg.mask_prob, gen)
    masked_regions = batch.context_index[slots]
    features = backbone.region_encoder(batch.regions)
    keep = torch.ones(len(features), 1, dtype=features.dtype)
    keep[masked_regions] = 0
    features = features * keep + (1 - keep) * model.heads.region_mask.to(features.dtype)
    hidden = backbone.encode(batch, features=features).hidden
    at_slots = hidden[:, batch.layout.context][slots]
    keys = [p.image for p in chosen]   # pair_batch laid the regions out in this order
    if task == "mrfr":
        if backbone.config.region_features == "cnn":
            target = torch.from_numpy(np.concatenate([corpus.thumbnails[k] for k in keys]))
        else:
            target = batch.regions.float()
        return F.mse_loss(model.mrfr_prediction(at_slots).float(), target[masked_regions])
    soft = torch.from_numpy(np.concatenate([corpus.soft_labels[k] for k in keys]))
    return F.kl_div(F.log_softmax(model.heads.mrc(at_slots).float(), -1), soft[masked_regions],
                    reduction="batchmean")


def heads_from(model: Pretrainer, run: Path) -> None:
    """Continue the task heads too when starting from a pretraining run: a detector fine-tuned
    on another corpus keeps its kind and colour classifiers instead of random ones, whose
    gradients would first scramble the CNN they sit on."""
    if not (run / "latest.pt").is_file():
        return
    trained = load_training_state(run / "latest.pt")["model"]
    own = model.state_dict()
    heads = {k: v for k, v in trained.items()
             if k.startswith("heads.") and k in own and own[k].shape == v.shape}
    model.load_state_dict(heads, strict=False)


@torch.no_grad()
def detector_accuracy(run: str | Path, root: str | Path, split: str = "test") -> dict:
    """How well a RAC-trained region CNN names the kind and colour of the regions that mostly
    cover one object (soft label >= 0.5), on one split: what separates a detector fine-tuned on
    a domain from a generic one."""
    run = Path(run)
    backbone, tokenizer, _ = load_checkpoint(run / BACKBONE_DIR)
    corpus = PretrainCorpus([root], backbone.config, tokenizer, progress=False, split=split)
    model = Pretrainer(backbone, len(corpus.kinds), len(corpus.colours))
    model.load_state_dict(load_training_state(run / "latest.pt")["model"])
    model.eval()
    hits = {"kind": [], "colour": []}
    for key in corpus.keys:
        features = backbone.region_encoder(torch.from_numpy(corpus.images[key].inputs)).float()
        for name, head, labels in (("kind", model.heads.rac_kind, corpus.soft_labels),
                                   ("colour", model.heads.rac_colour, corpus.colour_labels)):
            soft = labels[key]
            truth = soft.argmax(1)
            keep = (truth > 0) & (soft.max(1) >= 0.5)
            predicted = head(features).argmax(1).numpy()
            hits[name] += list(predicted[keep] == truth[keep])
    return {name: float(np.mean(h)) if h else float("nan") for name, h in hits.items()} | {
        "regions": len(hits["kind"]), "images": len(corpus.keys)}


def pretrain(roots: list[str | Path], out: str | Path, model_config: ModelConfig,
             cfg: PretrainConfig, *, resume: bool = False, progress: bool = True,
             stop_at: int | None = None, command: str | None = None) -> dict:
    """Pretrain on the train splits of `roots`; returns the summary written to summary.json.

    stop_at: leave after that step with the run resumable (RUN/latest.pt)."""
    started = time.time()
    out = Path(out)
    state_path = out / "latest.pt"
    if state_path.is_file() and not resume:
        raise FileExistsError(f"{out} already holds a pretraining run; pass --resume")
    tokenizer = InstructionTokenizer(max_len=model_config.max_text_len)
    torch.manual_seed(cfg.seed)
    vision = open_backbone(cfg.backbone)
    if vision is not None:
        model_config = with_backbone(model_config, vision)
    corpus = PretrainCorpus(roots, model_config, tokenizer, seed=cfg.data_seed, progress=progress,
                            backbone=vision)
    model = pretraining_model(model_config, cfg, corpus, tokenizer, vision)
    optimizer = make_optimizer(model, cfg)
    step, wall = restore(state_path, model, optimizer) if resume else (0, 0.0)
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        drop_records_after(out / "metrics.jsonl", step)
    else:
        (out / "pretrain_config.json").write_text(json.dumps(
            {"command": command, "model": model_config.to_dict(), "pretrain": asdict(cfg),
             "data": [str(r) for r in roots], "pairs": len(corpus.pairs),
             "images": len(corpus.images)}, indent=2))
    names = [t for t in TASKS if cfg.mix.get(t, 0) > 0]
    amp = autocast(cfg.precision)
    last = min(cfg.steps, stop_at or cfg.steps)
    losses: dict[str, list[float]] = {t: [] for t in names}
    bar = tqdm(total=cfg.steps, initial=step, disable=not progress, desc="pretrain")
    tick = time.perf_counter()
    while step < last:
        task, loss = pretrain_step(model, optimizer, corpus, cfg, step, names, amp)
        step += 1
        losses[task].append(loss)
        bar.update(1)
        if step % cfg.log_every == 0 or step == last:
            log_losses(out, bar, step, losses, cfg.log_every * cfg.batch_size /
                       max(time.perf_counter() - tick, 1e-9))
            losses = {t: [] for t in names}
            tick = time.perf_counter()
        if step % cfg.save_every == 0 or step == last:
            save(out, model, optimizer, tokenizer, cfg, step, lambda: wall + time.time() - started)
    bar.close()
    summary = {"steps": step, "pairs": len(corpus.pairs), "backbone": str(out / BACKBONE_DIR),
               "wall_seconds": wall + time.time() - started}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def pretraining_model(model_config: ModelConfig, cfg: PretrainConfig, corpus: PretrainCorpus,
                      tokenizer: InstructionTokenizer, vision: VisionBackbone | None
                      ) -> Pretrainer:
    """The backbone where cfg starts it (a run's task heads too), under the task heads."""
    if cfg.freeze_region_encoder and cfg.mix.get("rac", 0) > 0:
        raise ValueError("region attribute classification (rac) trains the region encoder; "
                         "drop it from --mix or do not freeze the encoder")
    backbone = TargetDependentUniter(model_config)
    if vision is not None:
        backbone.region_encoder.attach(vision)
    start_weights(backbone, cfg.init, cfg.region_encoder_init, tokenizer)
    backbone.region_encoder.requires_grad_(not cfg.freeze_region_encoder)
    model = Pretrainer(backbone, len(corpus.kinds), len(corpus.colours))
    if cfg.init:
        heads_from(model, Path(cfg.init))
    return model


def restore(state_path: Path, model: Pretrainer, optimizer: torch.optim.Optimizer
            ) -> tuple[int, float]:
    """Load RUN/latest.pt into the model, optimizer and RNG: (its step, its wall seconds)."""
    state = load_training_state(state_path)
    model.load_state_dict(state["model"])
    optimizer.load_state_dict(state["optimizer"])
    torch.set_rng_state(state["torch_rng"])
    return state["step"], state.get("wall_seconds", 0.0)


def pretrain_step(model: Pretrainer, optimizer: torch.optim.Optimizer, corpus: PretrainCorpus,
                  cfg: PretrainConfig, step: int, names: list[str], amp: torch.autocast
                  ) -> tuple[str, float]:
    """One optimizer step on the task and pairs that `step` draws (a function of cfg.seed and
    the step, so a resumed run draws the same): (the task, its loss)."""
    rng = np.random.default_rng(stable_seed(cfg.seed, "pretrain step", step))
    gen = torch.Generator().manual_seed(stable_seed(cfg.seed, "masks", step) % 2 ** 63)
    weights = np.array([cfg.mix[t] for t in names], float)
    task = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    chosen = [corpus.pairs[i] for i in rng.integers(len(corpus.pairs), size=cfg.batch_size)]
    model.train()
    for group in optimizer.param_groups:
        group["lr"] = learning_rate(step, cfg)
    with amp:
        loss = task_loss(model, corpus, task, chosen, cfg, rng, gen)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
    optimizer.step()
    return task, float(loss.detach())


def log_losses(out: Path, bar: tqdm, step: int, losses: dict[str, list[float]],
               samples_per_s: float) -> None:
    """A metrics line: each task's mean loss since the last line, also on the progress bar."""
    record = {"step": step, "samples_per_s": samples_per_s}
    record.update({f"loss_{t}": float(np.mean(v)) for t, v in losses.items() if v})
    with open(out / "metrics.jsonl", "a") as f:
        f.write(json.dumps(record) + "\n")
    bar.set_postfix({k[5:]: f"{v:.3f}" for k, v in record.items() if k.startswith("loss")})


def save(out: Path, model: Pretrainer, optimizer: torch.optim.Optimizer,
         tokenizer: InstructionTokenizer, cfg: PretrainConfig, step: int,
         wall_seconds: Callable[[], float]) -> None:
    """RUN/backbone, the checkpoint fine-tuning reads, and RUN/latest.pt, what resume reads."""
    save_checkpoint(out / BACKBONE_DIR, model.backbone, tokenizer,
                    extra={"pretrain_step": step, "pretrain_config": asdict(cfg)})
    tmp = out / "latest.pt.tmp"
    torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(),
                "step": step, "torch_rng": torch.get_rng_state(),
                "wall_seconds": wall_seconds()}, tmp)
    tmp.replace(out / "latest.pt")
