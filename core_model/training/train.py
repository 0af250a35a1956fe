"""Fine-tuning with the paper's recipe (Table I), exact resume, and DDP on the CPU.

`train` is the recipe, read top to bottom; its steps live beside it: the settings
(train_config.py), where the weights start (start.py), the optimizer and schedule
(optimizer.py), one step and the batch order (step.py), the auxiliary place and relation
losses (aux.py), evaluate and select (selection.py), the run folder (run_folder.py) and what a
resumed run reads back (resume.py).
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from ..data.dataset import MLUFIDataset
from ..data.spelling import instruction_words
from ..model.backbone import VisionBackbone, open_backbone, with_backbone
from ..model.checkpoint import LATEST_DIR
from ..model.config import ModelConfig
from ..model.model import TargetDependentUniter
from ..model.tokenizer import InstructionTokenizer
from ..runtime.precision import autocast, dtype_label, resolve_dtype
from .aux import AuxLoss, aux_losses
from .distributed import distributed, mean_over_ranks, ranks_max_difference
from .optimizer import learning_rate, make_optimizer
from .resume import Progress, restored, resumed, trainer_state
from .run_folder import STATE_FILE, Run
from .selection import UNSELECTED, evaluate_and_select, reselect
from .start import initial_model, uniter_start
from .step import Batches, set_region_encoder_frozen, train_mode, train_step
from .train_config import TrainConfig

SPLITS = ("train", "validation", "test")


def train(data: str | Path, out: str | Path, model_config: ModelConfig, cfg: TrainConfig, *,
          resume: bool = False, progress: bool = True, stop_at: int | None = None,
          command: str | None = None) -> dict:
    """Train, evaluating every cfg.eval_every steps; returns the summary written to summary.json.

    stop_at: leave after that step with the run resumable (split a long run into sessions)."""
    started = time.time()
    rank, world = distributed()
    out = Path(out)
    check_start(out, cfg, world, resume, model_config)
    tokenizer = InstructionTokenizer(max_len=model_config.max_text_len)
    backbone, model_config = vision_backbone(model_config, cfg)
    state = None
    if resume:
        model, tokenizer, cfg, state = resumed(out / LATEST_DIR, model_config, cfg, backbone)
    else:
        model = initial_model(model_config, cfg, tokenizer, backbone)
        if cfg.init_uniter:
            uniter_start(model, cfg, out if rank == 0 else None)
    set_region_encoder_frozen(model, cfg.freeze_region_encoder)
    datasets = open_splits(data, model, model_config, tokenizer, cfg, backbone,
                           progress and rank == 0)
    optimizer = make_optimizer(model, cfg)
    aux = aux_losses(optimizer, datasets["train"], model_config.hidden_size, cfg,
                     held_reference(model_config, cfg, tokenizer, backbone))
    loop = restored(state, optimizer, aux, started) if state else Progress(started)
    ddp = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    run = Run(out, rank, instruction_words(datasets["train"].records.values()),
              f"{data} train")
    if resume:
        run.drop_records_after(loop.step)
        run.note_resume(command)
    else:
        run.write("train_config.json", {
            "command": command, "model": model_config.to_dict(), "train": asdict(cfg),
            "dtype": dtype_label(resolve_dtype(cfg.precision)), "data": str(data),
            "world_size": world, "sizes": {k: len(v) for k, v in datasets.items()}})

    batches = Batches(datasets["train"], cfg, rank, world)
    amp = autocast(cfg.precision)
    bar = tqdm(total=cfg.steps, initial=loop.step, disable=not progress or rank != 0,
               desc="train", dynamic_ncols=True)
    extra = {"train_config": asdict(cfg), "data": str(data)}
    last = min(cfg.steps, stop_at or cfg.steps)
    if resume and reselect(loop.best, cfg.select) and rank == 0:
        # the saved best was picked by another figure: the resumed step stands first
        loop.best = evaluate_and_select(model, tokenizer, datasets, run, loop.step,
                                        dict(UNSELECTED), extra, cfg.select)
    train_mode(model, cfg.freeze_region_encoder)
    loop.window.restart()
    while loop.step < last:
        grad_norm = one_step(ddp, optimizer, batches, loop, cfg, amp, aux, world)
        bar.update(1)
        if loop.step % cfg.log_every == 0 or loop.step == cfg.steps:
            log_window(run, bar, loop, cfg, grad_norm, [a.name for a in aux])
        evaluate_now = loop.step % cfg.eval_every == 0 or loop.step == cfg.steps
        if evaluate_now or loop.step == last:
            if evaluate_now and rank == 0:
                loop.best = evaluate_and_select(model, tokenizer, datasets, run, loop.step,
                                                loop.best, extra, cfg.select)
                train_mode(model, cfg.freeze_region_encoder)
            run.save(LATEST_DIR, model, tokenizer, extra={**extra, "step": loop.step},
                     state=trainer_state(optimizer, loop, cfg, aux))
            if world > 1:
                dist.barrier()
            loop.window.restart()
    bar.close()
    summary = summarize(loop, datasets, world, ranks_max_difference(model) if world > 1 else 0.0)
    run.write("summary.json", summary)
    return summary


def check_start(out: Path, cfg: TrainConfig, world: int, resume: bool,
                model_config: ModelConfig) -> None:
    """Refuse, before any work, to overwrite a run, to split a batch unevenly or to hold an
    attention with nothing to hold it to (or a pointer, which no other head shares)."""
    if not resume and (out / LATEST_DIR / STATE_FILE).is_file():
        raise FileExistsError(f"{out} already holds a run; pass --resume to continue it or "
                              f"choose another --out")
    if cfg.batch_size % world:
        raise ValueError(f"batch size {cfg.batch_size} does not split over {world} processes")
    if cfg.attention_hold > 0 and (cfg.attention_aux <= 0 or not cfg.init):
        raise ValueError("--attention-hold holds --attention-aux's head where the --init "
                         "model put it: pass both")
    if cfg.attention_hold > 0 and model_config.pointer:
        raise ValueError("--attention-aux supervises the pointer of a model that has one, and "
                         "the pointer is its own: there is no head to hold (drop "
                         "--attention-hold)")


def held_reference(model_config: ModelConfig, cfg: TrainConfig, tokenizer: InstructionTokenizer,
                   backbone: VisionBackbone | None) -> TargetDependentUniter | None:
    """--attention-hold's reference: the --init model, loaded again (a resumed run's model has
    moved) and apart from the run's random stream; None when nothing is held."""
    if cfg.attention_hold <= 0:
        return None
    with torch.random.fork_rng():
        return initial_model(model_config, cfg, tokenizer, backbone)


def vision_backbone(model_config: ModelConfig, cfg: TrainConfig
                    ) -> tuple[VisionBackbone | None, ModelConfig]:
    """--backbone DIR opened, and the model config whose region features come from it."""
    backbone = open_backbone(cfg.backbone)
    if backbone is not None:
        return backbone, with_backbone(model_config, backbone, cfg.backbone_trainable)
    if cfg.backbone_trainable:
        raise ValueError("--backbone-trainable trains the last stage of --backbone DIR: pass it")
    return None, model_config


def open_splits(data: str | Path, model: TargetDependentUniter, model_config: ModelConfig,
                tokenizer: InstructionTokenizer, cfg: TrainConfig,
                backbone: VisionBackbone | None, progress: bool) -> dict[str, MLUFIDataset]:
    """The three splits as cfg sizes them (negatives drawn harder on train only); a frozen
    region CNN's features computed once here rather than at every step."""
    grouped = cfg.listwise > 0
    if grouped and (cfg.hard_negatives or cfg.place_swaps):
        raise ValueError("--hard-negatives and --place-swaps choose a pair's negative; "
                         "--listwise groups choose their own (look-alikes first): drop them")
    if not grouped and (cfg.instruction_noise or cfg.absent):
        raise ValueError("--instruction-noise and --absent shape listwise groups: add "
                         "--listwise W")
    datasets = {split: MLUFIDataset(data, split, model_config, tokenizer,
                                    size=cfg.sizes.get(split, "paper"), seed=cfg.data_seed,
                                    features_dir=cfg.features_dir, progress=progress,
                                    context_fraction=cfg.context_fraction,
                                    hard_negatives=cfg.hard_negatives if split == "train" else 0,
                                    place_swaps=cfg.place_swaps if split == "train" else 0,
                                    backbone=backbone, backbone_pixels=cfg.backbone_trainable
                                    and not cfg.freeze_region_encoder,
                                    **(dict(groups=cfg.group_size, noise=cfg.instruction_noise,
                                            absent=cfg.absent, absent_regions=cfg.absent_regions)
                                       if grouped and split == "train" else {}))
                for split in SPLITS}
    if cfg.freeze_region_encoder and model_config.region_features == "cnn":
        for dataset in datasets.values():
            dataset.encode_regions(model.region_encoder)
    if len(datasets["train"]) < cfg.batch_size:
        raise ValueError(f"the train split has {len(datasets['train'])} samples, fewer than one "
                         f"batch")
    return datasets


def one_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batches: Batches,
             loop: Progress, cfg: TrainConfig, amp: torch.autocast,
             aux: list[AuxLoss], world: int) -> torch.Tensor:
    """Take step loop.step on this rank's shard and add the global batch's loss, accuracy and
    auxiliary losses to the log window; returns the gradient norm before clipping."""
    shard = batches.shard(loop.step)
    batch = batches.dataset.collate(shard)
    labels = [(a, torch.from_numpy(a.labels[shard])) for a in aux]
    out, aux_values, grad_norm = train_step(model, optimizer, batch,
                                            learning_rate(loop.step, cfg), cfg, amp, labels,
                                            world)
    loop.step += 1
    stats = torch.cat([torch.stack([out.loss.detach().float(),
                                    (out.logits.argmax(-1) == batch.labels).float().mean()]),
                       aux_values.float()])
    loss, accuracy, *aux_means = mean_over_ranks(stats, world).tolist()
    loop.window.add((loss, accuracy, len(shard) * world, *aux_means))
    return grad_norm


def log_window(run: Run, bar: tqdm, loop: Progress, cfg: TrainConfig, grad_norm: torch.Tensor,
               aux_names: list[str]) -> None:
    """The metrics line of the steps since the last one, also shown on the progress bar."""
    record = loop.window.close(loop.step, learning_rate(loop.step - 1, cfg), grad_norm,
                               aux_names)
    bar.set_postfix(loss=f"{record['loss']:.4f}", acc=f"{record['accuracy']:.3f}",
                    samples_s=f"{record['samples_per_s']:.0f}")
    run.log(record)


def summarize(loop: Progress, datasets: dict[str, MLUFIDataset], world: int,
              sync: float) -> dict:
    """summary.json: the best step's validation and test figures, and how the run went."""
    best = loop.best
    return {"world_size": world, "ranks_max_weight_difference": sync,
            "best_step": best.get("step"), "selected_by": best.get("selected_by", "pair"),
            "validation_accuracy": best.get("accuracy"),
            **({"validation_top1": best["value"]} if best.get("selected_by") == "top1" else {}),
            "test_accuracy": best.get("test_accuracy"), "test_confusion": best.get("test"),
            "steps": loop.step, "sizes": {k: len(v) for k, v in datasets.items()},
            "wall_seconds": loop.wall_seconds()}


def seeds_summary(summaries: list[dict]) -> dict:
    acc = np.array([s["test_accuracy"] for s in summaries], dtype=float)
    return {"seeds": len(acc), "test_accuracy_mean": float(acc.mean()),
            "test_accuracy_std": float(acc.std(ddof=1)) if len(acc) > 1 else 0.0,
            "test_accuracies": acc.tolist()}
