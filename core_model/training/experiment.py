"""`tdu experiment table2`: the paper's Table II (and IV) on tdu's generated benchmark.

Every run lives in its own folder and is skipped once its summary.json exists, so an
interrupted experiment continues where it stopped. Every number in the report comes from those
summaries and from evaluating the saved checkpoints; nothing is typed by hand.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import torch

from ..data.dataset import split_for_checkpoint
from ..model.checkpoint import BEST_DIR, LATEST_DIR, load_checkpoint
from ..model.config import make_config
from ..scoring.evaluate import accuracy_by_kind, predict
from .pretrain import PretrainConfig, detector_accuracy, parse_mix, pretrain
from .run_folder import STATE_FILE
from .setting import setting
from .train import train
from .train_config import TrainConfig


@dataclass(frozen=True)
class Method:
    label: str
    model: dict = field(default_factory=dict)   # model config overrides
    train: dict = field(default_factory=dict)   # TrainConfig overrides
    pretrained: bool = True        # the transformer starts from the UNITER-style pretraining
    domain_detector: bool = True   # the region CNN was fine-tuned on this domain's train split


METHODS: dict[str, Method] = {
    "mtcm": Method("Baseline (MTCM approximation on tdu's region features)",
                   model={"architecture": "mtcm"}, pretrained=False),
    "generic-detector": Method("(i) Ours, region CNN not fine-tuned on this domain",
                               domain_detector=False),
    "late-fusion": Method("(ii) Ours, late fusion (not pretrained)",
                          model={"architecture": "late-fusion"}, pretrained=False),
    "half-context": Method("(iii) Ours, half the context regions",
                           train={"context_fraction": 0.5}),
    "no-pretraining": Method("(iv) Ours, no pretraining", pretrained=False),
    "full": Method("Ours (Target-dependent UNITER)"),
}


def parse_seeds(text: str) -> int | dict[str, int]:
    """"2" -> 2, "tabletop:2,room:5" -> {"tabletop": 2, "room": 5}."""
    try:
        if ":" not in text:
            return int(text)
        return {d: int(n) for d, _, n in (part.partition(":") for part in text.split(","))}
    except ValueError:
        raise ValueError(f"--seeds wants a count or domain:count pairs (tabletop:2,room:5), got "
                         f"{text!r}") from None


def comma_separated(text: str) -> tuple[str, ...]:
    """"a,b" -> ("a", "b")."""
    return tuple(text.split(","))


@dataclass
class ExperimentConfig:
    """The whole table's recipe; each field's help is its `tdu experiment` flag's
    (core_model/training/setting.py)."""

    domains: tuple[str, ...] = setting(("tabletop", "room"), "generated domains, comma "
                                       "separated", parse=comma_separated)
    seeds: int | dict[str, int] = setting(2, "seeds per cell, or per domain: tabletop:2,room:5",
                                          parse=parse_seeds)   # a small domain needs more
    config: str = setting("demo", "model config of every run: paper, demo or a JSON file")
    methods: tuple[str, ...] = setting(tuple(METHODS), f"subset of {', '.join(METHODS)}",
                                       parse=comma_separated)
    data_root: Path = setting(Path("data/table2"), "where the generated domains are written")
    out: Path = setting(Path("runs/table2"), "run folders, one per stage and cell")
    report: Path = setting(Path("docs/results.md"), "the Markdown file the table is written to")
    images: dict[str, int] = setting(help="images generated per domain", flag=None,
                                     factory=lambda: {"tabletop": 320, "room": 600})
    pretrain_images: dict[str, int] = setting(
        help="images generated per domain for the pretraining corpus", flag=None,
        factory=lambda: {"tabletop": 240, "room": 400})
    sizes: dict[str, dict[str, int]] = setting(
        help="samples per split of each domain (tdu train --sizes)", flag=None,
        factory=lambda: {"tabletop": {"train": 20_000, "validation": 710, "test": 612},
                         "room": {"train": 2_048, "validation": 210, "test": 232}})
    steps: int = setting(1_500, "fine-tuning steps of each run")
    batch_size: int = setting(32, "fine-tuning batch size")
    lr: float = setting(5e-4, "fine-tuning peak learning rate")
    eval_every: int = setting(500, "fine-tuning evaluates every this many steps")
    detector_steps: int = setting(800, "steps of the generic detector, on the pretraining corpus")
    domain_detector_steps: int = setting(300, "steps of its fine-tuning on one domain's train "
                                         "split")
    pretrain_steps: int = setting(1_500, "steps of the transformer's pretraining")
    # Matching alone, every negative from the pair's own image, no OT: the recipe that teaches
    # grounding here (docs/experiment-log.md, H9). UNITER's four tasks, as Table II first ran them:
    # pretrain_mix {"itm": 2, "mlm": 2, "mrfr": 1, "mrc": 1}, itm_hard_negatives 0.5, ot_weight 0.1.
    pretrain_mix: dict[str, float] = setting(
        help="pretraining tasks and ratios, as tdu pretrain --mix", parse=parse_mix,
        factory=lambda: {"itm": 1.0})
    itm_hard_negatives: float = setting(1.0, "share of ITM negatives from the pair's own image "
                                        "(1 grounds best: docs/experiment-log.md, H9)")
    ot_weight: float = setting(0.0, "weight of pretraining's word-region OT alignment")
    augment_detector: bool = setting(False, "train both detectors with random flip, shift, scale "
                                     "and brightness of the crops (tdu pretrain --augment)")
    precision: str = setting("auto", "every stage's --dtype (core_model/runtime/precision.py)",
                             flag=None)
    workers: int = setting(2, "processes that generate the data", flag=None)


def pretraining_text(cfg: ExperimentConfig) -> str:
    """The pretraining recipe in words, for the report."""
    tasks = ", ".join(f"{k.upper()} {w:g}" for k, w in cfg.pretrain_mix.items())
    text = (f"tasks mixed {tasks}" if len(cfg.pretrain_mix) > 1
            else f"{next(iter(cfg.pretrain_mix)).upper()} alone")
    if "itm" in cfg.pretrain_mix:
        share = cfg.itm_hard_negatives
        text += (" (" + ("every ITM negative from the pair's own image" if share == 1 else
                         f"ITM negatives {share:.0%} from the pair's own image, the rest from "
                         "another image")
                 + ", " + (f"OT weight {cfg.ot_weight:g}" if cfg.ot_weight else "no OT") + ")")
    return text


def ensure_data(path: Path, domain: str, images: int, seed: int, workers: int) -> Path:
    from ..data.synth import generate
    if not (path / "synth.json").is_file():
        generate(domain, path, images, seed, workers=workers, overwrite=True)
    return path


def check_reusable(out: Path, file: str, section: str, wanted: PretrainConfig | TrainConfig
                   ) -> None:
    """A stage found in --out is reused only if it ran with the settings asked for now; a
    setting it predates counts as that setting's default. The precision is not compared: it
    sets the speed (and bf16 rounding), so a stage run in bf16 is reused on a CPU without it."""
    path = out / file
    if not path.is_file():
        return
    saved = json.loads(path.read_text())[section]
    want, default = (json.loads(json.dumps(asdict(c))) for c in (wanted, type(wanted)()))
    differ = [k for k, v in want.items()
              if k != "precision" and saved.get(k, default[k]) != v]
    if differ:
        raise ValueError(f"{out} was run with other settings ({', '.join(differ)}); pass "
                         "another --out, or delete that folder to redo it")


def ensure_pretrained(out: Path, roots: list[Path], config: str, cfg: PretrainConfig,
                      progress: bool) -> dict:
    """One pretraining stage, skipped once done and resumed when interrupted."""
    check_reusable(out, "pretrain_config.json", "pretrain", cfg)
    if not (out / "summary.json").is_file():
        pretrain(roots, out, make_config(config), cfg, resume=(out / "latest.pt").is_file(),
                 progress=progress)
    return json.loads((out / "summary.json").read_text())


def run_table2(cfg: ExperimentConfig, command: str, progress: bool = True, jobs: int = 1
               ) -> Path:
    """The paper's pipeline in tdu's terms: a generic detector (the region CNN trained to name
    kinds and colours, RAC, on scenes other than the benchmark's), UNITER-style pretraining of the
    transformer on its fixed features, the detector fine-tuned on each domain's train split, and
    fine-tuning of every method on fixed (cached) region features, as UNITER reads Faster
    R-CNN's. With jobs > 1 the domains run side by side, one process each, after the shared
    stages; torch's threads are split between them."""
    start = time.time()
    reused = sum((run / "summary.json").is_file() for run in stage_and_run_dirs(cfg))
    data = {d: ensure_data(cfg.data_root / d, d, cfg.images[d], 0, cfg.workers)
            for d in cfg.domains}
    stages = shared_stages(cfg, progress)
    jobs = max(1, min(jobs, len(cfg.domains)))
    if jobs == 1:
        results = [run_domain(cfg, d, progress) for d in cfg.domains]
    else:
        threads = max(1, torch.get_num_threads() // jobs)
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            results = list(pool.map(partial(run_domain, cfg, progress=False, threads=threads),
                                    cfg.domains))
    summaries: dict[tuple[str, str], list[dict]] = {}
    for stage, runs in results:
        stages.update(stage)
        summaries.update(runs)
    return write_report(cfg, summaries, stages, data, command, time.time() - start, jobs,
                        reused)


def domain_seeds(cfg: ExperimentConfig, domain: str) -> int:
    return cfg.seeds[domain] if isinstance(cfg.seeds, dict) else cfg.seeds


def seeds_differ(cfg: ExperimentConfig) -> bool:
    return len({domain_seeds(cfg, d) for d in cfg.domains}) > 1


def seeds_text(cfg: ExperimentConfig) -> str:
    if not seeds_differ(cfg):
        return f"{domain_seeds(cfg, cfg.domains[0])} seeds per cell"
    return "seeds per cell: " + ", ".join(f"{domain_seeds(cfg, d)} on {d}" for d in cfg.domains)


def run_dir(cfg: ExperimentConfig, domain: str, method: str, seed: int) -> Path:
    return cfg.out / domain / method / f"seed{seed}"


def stage_and_run_dirs(cfg: ExperimentConfig) -> list[Path]:
    dirs = [cfg.out / "detector", cfg.out / "pretrain"]
    for d in cfg.domains:
        dirs += [cfg.out / d / "detector"] + [run_dir(cfg, d, k, i) for k in cfg.methods
                                              for i in range(domain_seeds(cfg, d))]
    return dirs


def shared_stages(cfg: ExperimentConfig, progress: bool) -> dict[str, dict]:
    """The generic detector and the pretraining, on every domain's pretraining scenes
    (whichever domains this invocation fine-tunes), so that all domains share them."""
    corpus = [ensure_data(cfg.data_root / f"{d}-pretrain", d, n, 1000 + i, cfg.workers)
              for i, (d, n) in enumerate(cfg.pretrain_images.items())]
    detector, pre = cfg.out / "detector", cfg.out / "pretrain"
    stages = {"generic detector": ensure_pretrained(detector, corpus, cfg.config, PretrainConfig(
        steps=cfg.detector_steps, batch_size=cfg.batch_size, lr=1e-3, mix={"rac": 1},
        augment=cfg.augment_detector, precision=cfg.precision), progress)}
    stages["pretraining"] = ensure_pretrained(pre, corpus, cfg.config, PretrainConfig(
        steps=cfg.pretrain_steps, batch_size=cfg.batch_size, mix=dict(cfg.pretrain_mix),
        itm_hard_negatives=cfg.itm_hard_negatives, ot_weight=cfg.ot_weight, init=str(detector),
        freeze_region_encoder=True, precision=cfg.precision), progress)
    return stages


def run_domain(cfg: ExperimentConfig, domain: str, progress: bool, threads: int | None = None
               ) -> tuple[dict[str, dict], dict[tuple[str, str], list[dict]]]:
    """One domain's detector fine-tuning and every method's seeds, each skipped once done and
    resumed when interrupted."""
    if threads:
        torch.set_num_threads(threads)
    data = cfg.data_root / domain
    detector, pre = cfg.out / "detector", cfg.out / "pretrain"
    domain_detector = cfg.out / domain / "detector"
    stages = {f"{domain} detector": ensure_pretrained(
        domain_detector, [data], cfg.config, PretrainConfig(
            steps=cfg.domain_detector_steps, batch_size=cfg.batch_size, lr=5e-4,
            mix={"rac": 1}, init=str(detector), augment=cfg.augment_detector,
            precision=cfg.precision), progress)}
    summaries: dict[tuple[str, str], list[dict]] = {}
    for key in cfg.methods:
        method = METHODS[key]
        for seed in range(domain_seeds(cfg, domain)):
            run = run_dir(cfg, domain, key, seed)
            train_cfg = TrainConfig(
                steps=cfg.steps, batch_size=cfg.batch_size, lr=cfg.lr, seed=seed,
                eval_every=cfg.eval_every, sizes=dict(cfg.sizes[domain]),
                freeze_region_encoder=True, init=str(pre) if method.pretrained else None,
                precision=cfg.precision,
                region_encoder_init=str(domain_detector if method.domain_detector
                                        else detector), **method.train)
            check_reusable(run, "train_config.json", "train", train_cfg)
            if (run / "summary.json").is_file():
                summary = json.loads((run / "summary.json").read_text())
            else:
                summary = train(data, run, make_config(cfg.config, **method.model), train_cfg,
                                resume=(run / LATEST_DIR / STATE_FILE).is_file(),
                                progress=progress)
            summaries.setdefault((domain, key), []).append(summary)
    return stages, summaries


def mean_std(values: list[float]) -> str:
    a = 100 * np.asarray(values, float)
    return f"{a.mean():.1f} ± {a.std(ddof=1) if len(a) > 1 else 0.0:.1f}"


def kind_accuracy(cfg: ExperimentConfig, domain: str, key: str, data: Path) -> dict[str, dict]:
    """Test accuracy by instruction kind of one method's best checkpoints, mean over seeds;
    each evaluated with the context it was trained with."""
    runs = []
    for seed in range(domain_seeds(cfg, domain)):
        model, tokenizer, meta = load_checkpoint(
            cfg.out / domain / key / f"seed{seed}" / BEST_DIR)
        ds = split_for_checkpoint(data, "test", model.config, tokenizer, meta,
                                  size=cfg.sizes[domain]["test"], progress=False)
        runs.append(accuracy_by_kind(ds.samples, predict(model, ds)))
    return {g: {"n": runs[0][g]["n"],
                "accuracy": float(np.mean([r[g]["accuracy"] for r in runs]))} for g in runs[0]}


def verdict(full: list[float], other: list[float]) -> str:
    """yes / no when the means differ by more than two standard errors, else too close."""
    a, b = np.asarray(full, float), np.asarray(other, float)
    if len(a) < 2 or len(b) < 2:
        return "yes" if a.mean() > b.mean() else "no"
    se = np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b))
    if abs(a.mean() - b.mean()) <= 2 * se:
        return "too close to call (within two standard errors over the seeds)"
    return "yes" if a.mean() > b.mean() else "no"


def write_report(cfg: ExperimentConfig, summaries: dict, stages: dict[str, dict],
                 data: dict[str, Path], command: str, seconds: float, jobs: int = 1,
                 reused: int = 0) -> Path:
    domains = list(cfg.domains)
    compute = sum(s["wall_seconds"] for s in stages.values()) + sum(
        s["wall_seconds"] for runs in summaries.values() for s in runs)
    lines = ["## Table II and Table IV on tdu's generated benchmark", "",
             f"Produced by `{command}` on {platform.machine()} ({os.cpu_count()} cores), "
             f"{seeds_text(cfg)}. Every stage and run together took "
             f"{compute / 3600:.2f} h of compute (the sum of their wall times); this "
             f"invocation took {seconds / 3600:.2f} h"
             + (f", {jobs} domains side by side" if jobs > 1 else "")
             + f", and reused {reused} of the {len(stages) + sum(map(len, summaries.values()))}"
             " stages and runs from an earlier one.", "",
             "The pipeline, in the paper's terms:", "",
             f"1. *Detector*: the region CNN learns object kinds and colours (RAC) on separately "
             f"generated scenes of {', '.join(cfg.pretrain_images)}, {cfg.detector_steps} steps "
             f"({stages['generic detector']['wall_seconds'] / 60:.1f} min).",
             f"2. *Pretraining*: {pretraining_text(cfg)} on that detector's fixed "
             f"features, the same scenes, {cfg.pretrain_steps} steps "
             f"({stages['pretraining']['wall_seconds'] / 60:.1f} min).",
             f"3. *Detector fine-tuning on each dataset*: RAC again on the domain's train split, "
             f"{cfg.domain_detector_steps} steps; method (i) skips it.",
             f"4. *Fine-tuning*: configuration `{cfg.config}`, {cfg.steps} steps of batch "
             f"{cfg.batch_size}, lr {cfg.lr:g}, region features fixed and cached (UNITER reads "
             f"Faster R-CNN features the same way), evaluation every {cfg.eval_every} steps; "
             f"the test accuracy is the one at the best validation accuracy (the paper's "
             f"protocol). Methods marked *not pretrained* start from all-MiniLM-L6-v2's word "
             f"embeddings only.", "",
             "Splits (samples): " + "; ".join(
                 f"{d} " + ", ".join(f"{k} {v}" for k, v in summaries[(d, cfg.methods[0])][0]
                                     ["sizes"].items()) for d in domains) + ".", "",
             "### Table II: test accuracy [%], mean ± std over seeds", "",
             "| Method | " + " | ".join(
                 f"{d} ({domain_seeds(cfg, d)} seeds)" if seeds_differ(cfg) else d
                 for d in domains) + " |",
             "|---|" + "---|" * len(domains)]
    for key in cfg.methods:
        cells = [mean_std([s["test_accuracy"] for s in summaries[(d, key)]]) for d in domains]
        lines.append(f"| {METHODS[key].label} | " + " | ".join(cells) + " |")
    lines += ["", "### Does each comparison go the paper's way?", ""]
    for d in domains:
        if (d, "full") not in summaries:
            continue
        full = [s["test_accuracy"] for s in summaries[(d, "full")]]
        for key in cfg.methods:
            if key == "full":
                continue
            other = [s["test_accuracy"] for s in summaries[(d, key)]]
            lines.append(f"- {d}: full model {100 * np.mean(full):.1f} vs {METHODS[key].label} "
                         f"{100 * np.mean(other):.1f} (difference "
                         f"{100 * (np.mean(full) - np.mean(other)):+.1f} points): "
                         f"{verdict(full, other)}")
    lines += ["", "### The detector on each domain's test images", "",
              "Kind and colour accuracy of the region CNN's RAC heads on test-split regions that "
              "mostly cover one object (soft label >= 0.5): what method (i) changes.", "",
              "| domain | detector | regions | kind [%] | colour [%] |", "|---|---|---|---|---|"]
    for d in domains:
        for name, run in (("generic (method i)", cfg.out / "detector"),
                          ("fine-tuned on this domain", cfg.out / d / "detector")):
            a = detector_accuracy(run, data[d])
            lines.append(f"| {d} | {name} | {a['regions']} | {100 * a['kind']:.1f} | "
                         f"{100 * a['colour']:.1f} |")
    lines += ["", "### Table IV: confusion matrix of the full model (seed 0, test split)", "",
              "| | " + " | ".join(domains) + " |", "|---|" + "---|" * len(domains)]
    for cell in ("tp", "tn", "fp", "fn"):
        lines.append(f"| {cell.upper()} | " + " | ".join(
            str(summaries[(d, "full")][0]["test_confusion"][cell]) for d in domains) + " |")
    lines += ["", "### Test accuracy [%] by instruction kind, mean over seeds", "",
              "Where a comparison above is too close to call, these rows show whether the "
              "instructions the ablated part should matter for (relations and locations for "
              "context, attributes for the detector) are where the methods differ.", ""]
    for d in domains:
        by_kind = {key: kind_accuracy(cfg, d, key, data[d]) for key in cfg.methods}
        groups = sorted(by_kind[cfg.methods[0]], key=lambda g: (g != "all", g))
        lines += [f"**{d}**", "", "| instructions | n | " + " | ".join(cfg.methods) + " |",
                  "|---|---|" + "---|" * len(cfg.methods)]
        for g in groups:
            n = by_kind[cfg.methods[0]][g]["n"]
            lines.append(f"| {g} | {n} | " + " | ".join(
                f"{100 * by_kind[k][g]['accuracy']:.1f}" for k in cfg.methods) + " |")
        lines.append("")
    cfg.report.parent.mkdir(parents=True, exist_ok=True)
    start, end = "<!-- table2:start -->", "<!-- table2:end -->"
    body = "\n".join(lines)
    old = cfg.report.read_text() if cfg.report.is_file() else ""
    if start in old and end in old:
        text = old[:old.index(start)] + start + "\n" + body + "\n" + old[old.index(end):]
    else:
        text = old + ("\n" if old else "") + start + "\n" + body + "\n" + end + "\n"
    cfg.report.write_text(text)
    return cfg.report
