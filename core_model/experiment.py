"""`tdu experiment table2`: the paper's Table II (and IV) on tdu's generated benchmark.

Every run lives in its own folder and is skipped once its summary.json exists, so an
interrupted experiment continues where it stopped. Every number in the report comes from those
summaries and from evaluating the saved checkpoints; nothing is typed by hand.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .checkpoint import load_checkpoint
from .config import make_config
from .dataset import MLUFIDataset
from .evaluate import accuracy_by_kind, predict
from .pretrain import PretrainConfig, pretrain
from .train import STATE_FILE, TrainConfig, train


@dataclass(frozen=True)
class Method:
    label: str
    model: dict = field(default_factory=dict)   # model config overrides
    train: dict = field(default_factory=dict)   # TrainConfig overrides
    pretrained: bool = True


METHODS: dict[str, Method] = {
    "mtcm": Method("Baseline (MTCM approximation on tdu's region features)",
                   model={"architecture": "mtcm"}, pretrained=False),
    "frozen": Method("(i) Ours, region encoder frozen (pretrained, not fine-tuned)",
                     train={"freeze_region_encoder": True}),
    "late-fusion": Method("(ii) Ours, late fusion (not pretrained)",
                          model={"architecture": "late-fusion"}, pretrained=False),
    "half-context": Method("(iii) Ours, half the context regions",
                           train={"context_fraction": 0.5}),
    "no-pretraining": Method("(iv) Ours, no pretraining", pretrained=False),
    "full": Method("Ours (Target-dependent UNITER)"),
}


@dataclass
class ExperimentConfig:
    domains: tuple[str, ...] = ("tabletop", "room")
    seeds: int = 3
    config: str = "demo"
    methods: tuple[str, ...] = tuple(METHODS)
    data_root: Path = Path("data/table2")
    out: Path = Path("runs/table2")
    report: Path = Path("docs/results.md")
    images: dict[str, int] = field(default_factory=lambda: {"tabletop": 320, "room": 600})
    pretrain_images: dict[str, int] = field(default_factory=lambda: {"tabletop": 240,
                                                                     "room": 400})
    sizes: dict[str, dict[str, int]] = field(default_factory=lambda: {
        "tabletop": {"train": 20_000, "validation": 710, "test": 612},
        "room": {"train": 2_048, "validation": 210, "test": 232}})
    steps: int = 2_500
    batch_size: int = 32
    lr: float = 5e-4
    eval_every: int = 500
    pretrain_steps: int = 3_000
    workers: int = 2


def ensure_data(path: Path, domain: str, images: int, seed: int, workers: int) -> Path:
    from .synth import generate
    if not (path / "synth.json").is_file():
        generate(domain, path, images, seed, workers=workers, overwrite=True)
    return path


def run_table2(cfg: ExperimentConfig, command: str, progress: bool = True) -> Path:
    start = time.time()
    data = {d: ensure_data(cfg.data_root / d, d, cfg.images[d], 0, cfg.workers)
            for d in cfg.domains}
    # The pretraining corpus: other scenes (other seeds), both domains mixed, train splits only.
    corpus = [ensure_data(cfg.data_root / f"{d}-pretrain", d, cfg.pretrain_images[d], 1000 + i,
                          cfg.workers) for i, d in enumerate(cfg.domains)]
    model_config = make_config(cfg.config)
    pre = cfg.out / "pretrain"
    if not (pre / "done.json").is_file():
        summary = pretrain(corpus, pre, model_config,
                           PretrainConfig(steps=cfg.pretrain_steps, batch_size=cfg.batch_size),
                           resume=(pre / "latest.pt").is_file(), progress=progress)
        (pre / "done.json").write_text(json.dumps(summary))
    summaries: dict[tuple[str, str], list[dict]] = {}
    for domain in cfg.domains:
        for key in cfg.methods:
            method = METHODS[key]
            for seed in range(cfg.seeds):
                run = cfg.out / domain / key / f"seed{seed}"
                if (run / "summary.json").is_file():
                    summary = json.loads((run / "summary.json").read_text())
                else:
                    train_cfg = TrainConfig(
                        steps=cfg.steps, batch_size=cfg.batch_size, lr=cfg.lr, seed=seed,
                        eval_every=cfg.eval_every, sizes=dict(cfg.sizes[domain]),
                        init=str(pre) if method.pretrained else None, **method.train)
                    summary = train(data[domain], run, make_config(cfg.config, **method.model),
                                    train_cfg, resume=(run / "latest" / STATE_FILE).is_file(),
                                    progress=progress)
                summaries.setdefault((domain, key), []).append(summary)
    report = write_report(cfg, summaries, data, command, time.time() - start)
    return report


def mean_std(values: list[float]) -> str:
    a = 100 * np.asarray(values, float)
    return f"{a.mean():.1f} ± {a.std(ddof=1) if len(a) > 1 else 0.0:.1f}"


def write_report(cfg: ExperimentConfig, summaries: dict, data: dict[str, Path], command: str,
                 seconds: float) -> Path:
    domains = list(cfg.domains)
    lines = ["## Table II and Table IV on tdu's generated benchmark", "",
             f"Produced by `{command}` on {platform.machine()} with "
             f"{cfg.seeds} seeds per cell; this run took {seconds / 3600:.2f} h of wall time "
             f"(runs already finished by an earlier invocation are read, not retrained).", "",
             f"Configuration `{cfg.config}`, {cfg.steps} steps of batch {cfg.batch_size}, "
             f"lr {cfg.lr:g}, evaluation every {cfg.eval_every} steps; the test accuracy is the "
             f"one at the best validation accuracy (the paper's protocol). Pretraining: "
             f"{cfg.pretrain_steps} steps on separately generated scenes of "
             f"{', '.join(domains)} (train splits only).", "",
             "### Table II: test accuracy [%], mean ± std over seeds", "",
             "| Method | " + " | ".join(domains) + " |",
             "|---|" + "---|" * len(domains)]
    for key in cfg.methods:
        cells = [mean_std([s["test_accuracy"] for s in summaries[(d, key)]]) for d in domains]
        lines.append(f"| {METHODS[key].label} | " + " | ".join(cells) + " |")
    lines += ["", "### Does each comparison go the paper's way?", ""]
    for d in domains:
        full = np.mean([s["test_accuracy"] for s in summaries[(d, "full")]]) \
            if (d, "full") in summaries else None
        for key in cfg.methods:
            if key == "full" or full is None:
                continue
            other = np.mean([s["test_accuracy"] for s in summaries[(d, key)]])
            verdict = "yes" if full > other else "no"
            lines.append(f"- {d}: full model {100 * full:.1f} vs {METHODS[key].label} "
                         f"{100 * other:.1f} (difference {100 * (full - other):+.1f} points): "
                         f"{verdict}")
    lines += ["", "### Table IV: confusion matrix of the full model (seed 0, test split)", "",
              "| | " + " | ".join(domains) + " |", "|---|" + "---|" * len(domains)]
    for cell in ("tp", "tn", "fp", "fn"):
        lines.append(f"| {cell.upper()} | " + " | ".join(
            str(summaries[(d, "full")][0]["test_confusion"][cell]) for d in domains) + " |")
    lines += ["", "### Full model (seed 0): test accuracy by instruction kind", ""]
    for d in domains:
        model, tokenizer, meta = load_checkpoint(cfg.out / d / "full" / "seed0" / "best")
        ds = MLUFIDataset(data[d], "test", model.config, tokenizer,
                          size=cfg.sizes[d]["test"], progress=False)
        by_kind = accuracy_by_kind(ds.samples, predict(model, ds))
        lines += [f"**{d}**", "", "| instructions | n | accuracy [%] |", "|---|---|---|"]
        for group, m in sorted(by_kind.items(), key=lambda kv: (kv[0] != "all", kv[0])):
            lines.append(f"| {group} | {m['n']} | {100 * m['accuracy']:.1f} |")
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
