"""Fine-tuning with the paper's recipe (Table I), exact resume, and DDP on the CPU.

Run folder:
  metrics.jsonl          one JSON object per log step and per evaluation
  latest/                checkpoint + trainer_state.pt (optimizer, schedule, data position, RNG)
  best/                  checkpoint at the best validation accuracy so far
  summary.json           written at the end: best step, its validation and test accuracy
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from tqdm import tqdm

from ..data.dataset import DataConfigError, MLUFIDataset, training_order
from ..model.architectures import build_model
from ..model.backbone import VisionBackbone, attached_backbone, open_backbone, with_backbone
from ..model.checkpoint import (
    BEST_DIR,
    LATEST_DIR,
    CheckpointError,
    drop_records_after,
    load_checkpoint,
    load_training_state,
    resolve_checkpoint,
    save_checkpoint,
)
from ..model.config import ModelConfig
from ..model.model import Batch, ModelOutput, TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer
from ..runtime.precision import autocast, dtype_label, resolve_dtype
from ..scoring.evaluate import confusion, predict
from .text_init import apply_text_init
from .uniter_init import apply_uniter_init

STATE_FILE = "trainer_state.pt"
# What a saved run used for the settings it predates, where today's default differs.
PREDATES = {"bucket_pool": 0}


@dataclass
class TrainConfig:
    """Table I of the paper; warm-up and clipping as UNITER's fine-tuning configs (its
    referring-expression run clips at 2.0 and warms up for 1.5k of its 24k steps)."""

    steps: int = 20_000
    batch_size: int = 8
    lr: float = 8e-5
    betas: tuple[float, float] = (0.9, 0.98)
    eps: float = 1e-6
    weight_decay: float = 0.01
    warmup: float = 0.1           # fraction of the steps
    clip: float = 2.0
    eval_every: int = 2_000
    log_every: int = 50
    seed: int = 0
    precision: str = "auto"       # --dtype: auto (bf16 autocast where native), float32 or
    #                               bfloat16; runs saved before `auto` say bf16 or fp32
    bucket_pool: int = 16         # batches drawn from pools of this many, sorted by length,
    #                               so a batch pads less; 0: no bucketing
    freeze_region_encoder: bool = False
    per_image: int = 4            # samples of one image kept together in a batch
    sizes: dict[str, int | str | None] = field(
        default_factory=lambda: {"train": "paper", "validation": "paper", "test": "paper"})
    context_fraction: float = 1.0  # 0.5: ablation (iii), half the context regions
    hard_negatives: float = 0.0    # train split: chance a negative is another object of its kind
    place_swaps: float = 0.0       # train split: chance a negative is the target under the
    #                                instruction with another box named (generated tabletop)
    place_aux: float = 0.0         # weight of the auxiliary place loss (`PlaceHeads`)
    geometry_lr_scale: float = 1.0  # learning-rate multiplier for the geometry bias, which starts
    #                                 at zero when grown on an --init that lacks it
    data_seed: int = 0
    features_dir: str | None = None
    init: str | None = None       # a pretraining run or checkpoint to start from
    region_encoder_init: str | None = None  # a run or checkpoint whose region CNN replaces
    #                                         the one from init (a detector trained on this domain)
    backbone: str | None = None   # a local vision model's folder: region features from it
    backbone_trainable: bool = False  # its last stage trains (each step reads the images)
    init_uniter: str | None = None  # a UNITER state dict: embeddings and layers start from it
    uniter_layers: list[int] | None = None  # which of its layers (default: the first ones)


def learning_rate(step: int, cfg: TrainConfig) -> float:
    """Linear warm-up, then linear decay to zero (UNITER's warmup_linear)."""
    warm = max(1, int(cfg.warmup * cfg.steps))
    if step < warm:
        return cfg.lr * (step + 1) / warm
    return cfg.lr * max(1e-8 / cfg.lr, (cfg.steps - step) / max(1, cfg.steps - warm))


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    """AdamW; no weight decay on biases, LayerNorms and other 1-d parameters; the geometry
    bias's own learning rate scaled by cfg.geometry_lr_scale (`lr_scale` of its groups)."""
    bias = getattr(model, "geometry_bias", None)
    geometry = {id(p) for p in bias.parameters()} if bias is not None else set()
    trainable = [p for p in model.parameters() if p.requires_grad]
    groups = [{"params": [p for p in trainable if (id(p) in geometry) == is_bias
                          and (p.ndim >= 2) == decays],
               "weight_decay": cfg.weight_decay if decays else 0.0,
               "lr_scale": getattr(cfg, "geometry_lr_scale", 1.0) if is_bias else 1.0}
              for is_bias in (False, True) for decays in (True, False)]
    return torch.optim.AdamW([g for g in groups if g["params"]], lr=cfg.lr, betas=cfg.betas,
                             eps=cfg.eps, fused=True)


class PlaceHeads(torch.nn.Module):
    """Training-only linear heads on the target token's final state: which place (bin, shelf)
    the instruction names (or that it names none), and which the candidate lies in. Matching the
    two is what "in the upper left box" asks for, but that match is a product of two features a
    model that has not learnt them does not carry: a saddle. Trained on swapped-box pairs alone,
    the demo model that came before these heads stays at log 2; with these two first-order
    targets it leaves it within 300 steps (docs/experiment-log.md). The heads are not part of the
    checkpoint's model."""

    def __init__(self, hidden_size: int, num_places: int):
        super().__init__()
        self.named = torch.nn.Linear(hidden_size, num_places + 1)  # the last: none named
        self.own = torch.nn.Linear(hidden_size, num_places)

    def loss(self, target_state: torch.Tensor, named: torch.Tensor,
             own: torch.Tensor) -> torch.Tensor:
        """Mean cross-entropy of each head over the samples that have its label (-1: none)."""
        total = target_state.new_zeros((), dtype=torch.float32)
        for head, labels in ((self.named, named), (self.own, own)):
            known = labels >= 0
            if known.any():
                total = total + F.cross_entropy(head(target_state[known]).float(), labels[known])
        return total


def place_heads_for(train_set: MLUFIDataset, hidden_size: int) -> tuple[PlaceHeads, np.ndarray]:
    """The heads and the [N, 2] (named, own) place labels of the train split."""
    places = train_set.places()
    named, own = train_set.place_labels(places)
    if not places or (named[named >= 0] == len(places)).all():
        raise DataConfigError(
            f"--place-aux needs data that records where each object lies and which place each "
            f"instruction names (tdu synth data does); {train_set.root} {train_set.split} has "
            f"{len(places)} places and {int(((named >= 0) & (named < len(places))).sum())} "
            f"instructions naming one")
    return PlaceHeads(hidden_size, len(places)), np.stack([named, own], axis=1)


def set_region_encoder_frozen(model: TargetDependentUniter, frozen: bool) -> None:
    for p in model.region_encoder.parameters():
        p.requires_grad_(not frozen)


def train_mode(model: TargetDependentUniter, frozen_region_encoder: bool) -> None:
    """Dropout on; a frozen region encoder stays in eval mode (its BatchNorm statistics fixed)."""
    model.train()
    if frozen_region_encoder:
        model.region_encoder.eval()


def train_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: Batch, lr: float,
               cfg: TrainConfig, amp: torch.autocast,
               place: tuple[PlaceHeads, torch.Tensor] | None = None, world: int = 1
               ) -> tuple[ModelOutput, torch.Tensor, torch.Tensor]:
    """One optimizer step as `tdu train` takes it (bench/bench_train.py times this function):
    (the model's output, the place loss or 0, the gradient norm before clipping). `place`: the
    place heads and the batch's [B, 2] labels; `model` may be DDP-wrapped."""
    for group in optimizer.param_groups:
        group["lr"] = lr * group.get("lr_scale", 1.0)
    place_loss = torch.zeros(())
    with amp:
        out = model(batch, output_hidden=place is not None)
        loss = out.loss
        if place is not None:
            heads, labels = place
            place_loss = heads.loss(out.hidden[:, batch.layout.target], labels[:, 0],
                                    labels[:, 1])
            loss = loss + cfg.place_aux * place_loss
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if place is not None and world > 1:  # outside DDP: average their gradients here
        for p in place[0].parameters():
            dist.all_reduce(p.grad)
            p.grad /= world
    grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
    optimizer.step()
    return out, place_loss.detach(), grad_norm


class Run:
    """The run folder: metrics log and checkpoints, written by rank 0 only."""

    def __init__(self, out: Path, rank: int):
        self.out, self.rank = out, rank
        if rank == 0:
            out.mkdir(parents=True, exist_ok=True)

    def log(self, record: dict) -> None:
        if self.rank == 0:
            with open(self.out / "metrics.jsonl", "a") as f:
                f.write(json.dumps(record) + "\n")

    def save(self, name: str, model, tokenizer, extra: dict, state: dict | None = None) -> None:
        if self.rank != 0:
            return
        folder = save_checkpoint(self.out / name, model, tokenizer, extra=extra)
        if state is not None:
            tmp = folder / (STATE_FILE + ".tmp")
            torch.save(state, tmp)
            tmp.replace(folder / STATE_FILE)


def distributed() -> tuple[int, int]:
    """(rank, world size); starts the gloo process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
    return (dist.get_rank(), world) if world > 1 else (0, 1)


def initial_model(model_config: ModelConfig, cfg: TrainConfig, tokenizer: InstructionTokenizer,
                  backbone: VisionBackbone | None = None) -> TargetDependentUniter:
    torch.manual_seed(cfg.seed)
    model = build_model(model_config)
    if backbone is not None:
        model.region_encoder.attach(backbone)
    start_weights(model, cfg.init, cfg.region_encoder_init, tokenizer)
    return model


def uniter_start(model: TargetDependentUniter, cfg: TrainConfig, out: Path | None) -> None:
    """--init-uniter: copy what fits; with `out` (rank 0), write the report of every key to
    OUT/uniter_init.txt and say on stderr what did not fit."""
    if cfg.init:
        raise ValueError("--init and --init-uniter both say where the model starts: pick one")
    report = apply_uniter_init(model, cfg.init_uniter, cfg.uniter_layers)
    if out is None:
        return
    out.mkdir(parents=True, exist_ok=True)
    (out / "uniter_init.txt").write_text(report.text())
    print(f"--init-uniter {cfg.init_uniter}: {len(report.used)} tensors copied, "
          f"{len(report.unfit)} not fitting, {len(report.skipped)} keys skipped (every key in "
          f"{out / 'uniter_init.txt'})", file=sys.stderr)
    for line in report.unfit:
        print(f"  not fitting: {line}", file=sys.stderr)


def start_weights(model: TargetDependentUniter, init: str | None,
                  region_encoder_init: str | None, tokenizer: InstructionTokenizer) -> None:
    """What fine-tuning and pretraining start from: a run or checkpoint (else the text model's
    weights), then optionally another run's region CNN."""
    if init:
        init_from(model, init, tokenizer)
    else:
        apply_text_init(model, tokenizer)
    if region_encoder_init:
        region_encoder_from(model, region_encoder_init)


def region_encoder_from(model: TargetDependentUniter, path: str | Path) -> None:
    """Take only the region CNN of another run, the way the paper swaps in a Faster R-CNN
    fine-tuned on each dataset under a transformer pretrained on generic features."""
    folder = resolve_checkpoint(path)
    source, _, _ = load_checkpoint(folder, backbone=attached_backbone(model))
    keys = ("region_features", "cnn_channels", "feature_dim", "crop_size", "backbone",
            "backbone_trainable")
    differ = [k for k in keys if source.config.to_dict().get(k) != model.config.to_dict().get(k)]
    if differ:
        raise CheckpointError(f"the region encoder in {folder} does not fit the model being "
                              f"trained: {', '.join(differ)} differ")
    model.region_encoder.load_state_dict(source.region_encoder.state_dict())


# Config switches whose modules a model may add on top of an --init that lacks them.
GROWABLE = ("geometry_bias",)


def init_from(model: TargetDependentUniter, path: str | Path,
              tokenizer: InstructionTokenizer) -> None:
    """Start from a checkpoint, a fine-tuning run's best/, or a pretraining run's backbone/
    checkpoint (its ITM head initialises the classifier: same shape, same meaning). The configs
    must agree, except that the model may add a geometry bias the source lacks: it starts at
    zero, so the grown model starts out computing the source's function."""
    folder = resolve_checkpoint(path)
    source, source_tokenizer, _ = load_checkpoint(folder, backbone=attached_backbone(model))
    here, there = model.config.to_dict(), source.config.to_dict()
    grown = [k for k in GROWABLE if here[k] and not there[k]]
    differ = {k: (v, here[k]) for k, v in there.items()
              if k not in ("dropout", "attention_dropout", *grown) and here[k] != v}
    if differ:
        raise CheckpointError(f"--init {folder} does not fit the model being trained: " + ", ".join(
            f"{k} is {a} there, {b} here" for k, (a, b) in differ.items()))
    if source_tokenizer.fingerprint() != tokenizer.fingerprint():
        raise CheckpointError(f"--init {folder} was trained with another vocabulary")
    new = {k: v for k, v in model.state_dict().items() if k.split(".")[0] in grown}
    model.load_state_dict({**source.state_dict(), **new})


def train(data: str | Path, out: str | Path, model_config: ModelConfig, cfg: TrainConfig, *,
          resume: bool = False, progress: bool = True, stop_at: int | None = None,
          command: str | None = None) -> dict:
    """Train, evaluating every cfg.eval_every steps; returns the summary written to summary.json.

    stop_at: leave after that step with the run resumable (split a long run into sessions)."""
    started = time.time()
    rank, world = distributed()
    out = Path(out)
    latest = out / LATEST_DIR
    if not resume and (latest / STATE_FILE).is_file():
        raise FileExistsError(f"{out} already holds a run; pass --resume to continue it or "
                              f"choose another --out")
    if cfg.batch_size % world:
        raise ValueError(f"batch size {cfg.batch_size} does not split over {world} processes")

    tokenizer = InstructionTokenizer(max_len=model_config.max_text_len)
    backbone = open_backbone(cfg.backbone)
    if backbone is not None:
        model_config = with_backbone(model_config, backbone, cfg.backbone_trainable)
    elif cfg.backbone_trainable:
        raise ValueError("--backbone-trainable trains the last stage of --backbone DIR: pass it")
    state = None
    if resume:
        if not (latest / STATE_FILE).is_file():
            raise CheckpointError(f"nothing to resume: {latest / STATE_FILE} does not exist")
        model, tokenizer, meta = load_checkpoint(latest, backbone=backbone)
        if model.config != model_config:  # as read, so fields added since take defaults
            raise CheckpointError(f"{latest} was trained with another model config; resume "
                                  f"with the same --config")
        state = load_training_state(latest / STATE_FILE)
        cfg = TrainConfig(**{**PREDATES, **state["train_config"], "steps": cfg.steps})
    else:
        model = initial_model(model_config, cfg, tokenizer, backbone)
        if cfg.init_uniter:
            uniter_start(model, cfg, out if rank == 0 else None)
    set_region_encoder_frozen(model, cfg.freeze_region_encoder)

    datasets = {split: MLUFIDataset(data, split, model_config, tokenizer,
                                    size=cfg.sizes.get(split, "paper"), seed=cfg.data_seed,
                                    features_dir=cfg.features_dir, progress=progress and rank == 0,
                                    context_fraction=cfg.context_fraction,
                                    hard_negatives=cfg.hard_negatives if split == "train" else 0,
                                    place_swaps=cfg.place_swaps if split == "train" else 0,
                                    backbone=backbone, backbone_pixels=cfg.backbone_trainable
                                    and not cfg.freeze_region_encoder)
                for split in ("train", "validation", "test")}
    if cfg.freeze_region_encoder and model_config.region_features == "cnn":
        for dataset in datasets.values():
            dataset.encode_regions(model.region_encoder)
    train_set = datasets["train"]
    if len(train_set) < cfg.batch_size:
        raise ValueError(f"the train split has {len(train_set)} samples, fewer than one batch")

    optimizer = make_optimizer(model, cfg)
    place_heads, place_labels = None, None
    if cfg.place_aux > 0:
        with torch.random.fork_rng():  # their init leaves the run's dropout draws alone
            torch.manual_seed(cfg.seed)
            place_heads, place_labels = place_heads_for(train_set, model_config.hidden_size)
        optimizer.add_param_group({"params": list(place_heads.parameters()), "weight_decay": 0.0,
                                   "lr_scale": 1.0})
        if state is not None:
            place_heads.load_state_dict(state["place_heads"])
    step, best, wall = 0, {"accuracy": -1.0}, 0.0
    window: list[tuple] = []  # (loss, accuracy, samples, place loss) since the last log
    if state is not None:
        optimizer.load_state_dict(state["optimizer"])
        step, best = state["step"], state["best"]
        torch.set_rng_state(state["torch_rng"])
        window = state["log_window"]
        wall = state["wall_seconds"]
    ddp = (torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model)
    run = Run(out, rank)
    if resume and rank == 0:
        drop_records_after(out / "metrics.jsonl", step)
    if rank == 0 and not resume:
        (out / "train_config.json").write_text(json.dumps(
            {"command": command, "model": model_config.to_dict(), "train": asdict(cfg),
             "dtype": dtype_label(resolve_dtype(cfg.precision)), "data": str(data),
             "world_size": world, "sizes": {k: len(v) for k, v in datasets.items()}}, indent=2))

    batches_per_epoch = len(training_order(train_set, cfg.batch_size, 0, cfg.seed, cfg.per_image))
    amp = autocast(cfg.precision)
    bar = tqdm(total=cfg.steps, initial=step, disable=not progress or rank != 0,
               desc="train", dynamic_ncols=True)
    tick = time.perf_counter()
    extra = {"train_config": asdict(cfg), "data": str(data)}
    order_epoch, order = -1, []
    last = min(cfg.steps, stop_at or cfg.steps)
    train_mode(model, cfg.freeze_region_encoder)
    while step < last:
        epoch, position = divmod(step, batches_per_epoch)
        if epoch != order_epoch:
            order = training_order(train_set, cfg.batch_size, epoch, cfg.seed, cfg.per_image,
                                   cfg.bucket_pool)
            order_epoch = epoch
        indices = order[position]
        shard = indices[rank * (len(indices) // world):(rank + 1) * (len(indices) // world)]
        batch = train_set.collate(shard)
        place = (place_heads, torch.from_numpy(place_labels[shard])) if place_heads is not None else None
        out_, place_loss, grad_norm = train_step(ddp, optimizer, batch, learning_rate(step, cfg),
                                                 cfg, amp, place, world)
        step += 1
        stats = torch.stack([out_.loss.detach().float(),
                             (out_.logits.argmax(-1) == batch.labels).float().mean(), place_loss])
        if world > 1:  # log the global batch's figures, not rank 0's shard
            dist.all_reduce(stats)
            stats /= world
        loss_value, accuracy, place_value = stats.tolist()
        window.append((loss_value, accuracy, len(shard) * world, place_value))
        bar.update(1)
        if step % cfg.log_every == 0 or step == cfg.steps:
            now = time.perf_counter()
            loss = float(np.mean([w[0] for w in window]))
            acc = float(np.mean([w[1] for w in window]))
            rate = sum(w[2] for w in window) / max(now - tick, 1e-9)
            bar.set_postfix(loss=f"{loss:.4f}", acc=f"{acc:.3f}", samples_s=f"{rate:.0f}")
            record = {"step": step, "loss": loss, "accuracy": acc,
                      "lr": learning_rate(step - 1, cfg), "grad_norm": float(grad_norm),
                      "samples_per_s": rate}
            if place_heads is not None:
                record["place_loss"] = float(np.mean([w[3] for w in window]))
            run.log(record)
            window, tick = [], now
        evaluate_now = step % cfg.eval_every == 0 or step == cfg.steps
        if evaluate_now or step == last:
            if evaluate_now and rank == 0:
                best = evaluate_and_save(model, tokenizer, datasets, run, step, best, extra)
                train_mode(model, cfg.freeze_region_encoder)
            state = {"optimizer": optimizer.state_dict(), "step": step, "best": best,
                     "torch_rng": torch.get_rng_state(), "train_config": asdict(cfg),
                     "log_window": window, "wall_seconds": wall + time.time() - started,
                     "place_heads": place_heads.state_dict() if place_heads else None}
            run.save(LATEST_DIR, model, tokenizer, extra={**extra, "step": step}, state=state)
            if world > 1:
                dist.barrier()
            tick = time.perf_counter()
    bar.close()
    sync = ranks_max_difference(model) if world > 1 else 0.0
    summary = {"world_size": world, "ranks_max_weight_difference": sync,
               "best_step": best.get("step"), "validation_accuracy": best.get("accuracy"),
               "test_accuracy": best.get("test_accuracy"), "test_confusion": best.get("test"),
               "steps": step, "sizes": {k: len(v) for k, v in datasets.items()},
               "wall_seconds": wall + time.time() - started}
    if rank == 0:
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def ranks_max_difference(model: torch.nn.Module) -> float:
    """Largest |weight - rank 0's weight| over all ranks: 0.0 when DDP kept one model."""
    worst = torch.zeros(())
    for p in model.parameters():
        reference = p.detach().clone()
        dist.broadcast(reference, src=0)
        worst = torch.maximum(worst, (p.detach() - reference).abs().max())
    dist.all_reduce(worst, op=dist.ReduceOp.MAX)
    return float(worst)


def evaluate_and_save(model, tokenizer, datasets, run: Run, step: int, best: dict,
                      extra: dict) -> dict:
    """The paper's protocol: evaluate validation and test, keep the test figure at the best
    validation accuracy."""
    results = {}
    for split in ("validation", "test"):
        ds = datasets[split]
        probs = predict(model, ds)
        labels = np.array([s.label for s in ds.samples])
        results[split] = confusion(labels, probs > 0.5)
        run.log({"step": step, "split": split, **results[split]})
    if results["validation"]["accuracy"] > best["accuracy"]:
        best = {"step": step, "accuracy": results["validation"]["accuracy"],
                "test_accuracy": results["test"]["accuracy"], "test": results["test"]}
        run.save(BEST_DIR, model, tokenizer, extra={**extra, "step": step, "validation":
                                                   results["validation"], "test": results["test"]})
    if run.rank == 0:
        print(f"step {step}: validation {results['validation']['accuracy']:.4f}, test "
              f"{results['test']['accuracy']:.4f} (best validation {best['accuracy']:.4f} at step "
              f"{best['step']})", file=sys.stderr)
    return best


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


def seeds_summary(summaries: list[dict]) -> dict:
    acc = np.array([s["test_accuracy"] for s in summaries], dtype=float)
    return {"seeds": len(acc), "test_accuracy_mean": float(acc.mean()),
            "test_accuracy_std": float(acc.std(ddof=1)) if len(acc) > 1 else 0.0,
            "test_accuracies": acc.tolist()}
