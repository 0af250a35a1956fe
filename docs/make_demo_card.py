"""Ship a trained run as the package's demo model and write its model card from the run itself.

    python docs/make_demo_card.py --run runs/demo --ship

Evaluates RUN/best on the test split (paper-sized) of each domain its data merges, copies RUN/best into
core_model/demo_model (with --ship), and writes docs/demo-model.md. Every figure in the card is
read from the run folder or computed here.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
from pathlib import Path

import numpy as np

from core_model.checkpoint import load_checkpoint, read_meta
from core_model.dataset import MLUFIDataset
from core_model.evaluate import accuracy_by_kind, confusion, predict
from core_model.paths import BUNDLED_DEMO

KEEP = ("config.json", "model.safetensors", "tokenizer")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--run", type=Path, required=True)
    p.add_argument("--ship", action="store_true", help="copy RUN/best into the package")
    p.add_argument("--card", type=Path, default=Path("docs/demo-model.md"))
    p.add_argument("--results", type=Path, default=Path("docs/results.md"),
                   help="its demo section (between the demo markers) is rewritten")
    args = p.parse_args()

    summary = json.loads((args.run / "summary.json").read_text())
    train_config = json.loads((args.run / "train_config.json").read_text())
    model, tokenizer, meta = load_checkpoint(args.run / "best")
    seed = meta["extra"]["train_config"]["data_seed"]
    rows = []
    for folder in domain_folders(Path(train_config["data"])):
        domain = json.loads((folder / "synth.json").read_text())["domain"]
        ds = MLUFIDataset(folder, "test", model.config, tokenizer, size="paper", seed=seed,
                          progress=False)
        probs = predict(model, ds)
        m = confusion(np.array([s.label for s in ds.samples]), probs > 0.5)
        kinds = accuracy_by_kind(ds.samples, probs)
        rows.append((domain, m, kinds))

    weights = args.run / "best" / "model.safetensors"
    lines = [
        "# The shipped demo model", "",
        "Target-dependent UNITER in the `demo` configuration, trained on tdu's generated "
        "benchmark (both domains in one folder), shipped in `core_model/demo_model/` and opened "
        "by `Scorer.default()` and `tdu-viewer`. This card is written by "
        "`python docs/make_demo_card.py --run RUN --ship`.", "",
        "## How it was made", "",
        "Data (deterministic for its seed):", "", "```bash"]
    for folder in dict.fromkeys(data_folders(train_config)):
        lines += data_commands(Path(folder))
    lines += ["```", ""]
    lines += init_lines(train_config["train"].get("init"))
    lines += ["Training" + (", last stage:" if is_training_run(train_config) else ":"), "",
              "```bash",
              train_config.get("command") or "(command not recorded)", "```", "",
              f"- detector simulation and negative draw seed (`--data-seed`): {seed}",
              f"- samples: {summary['sizes']}",
              f"- steps: {summary['steps']}, best validation at step {summary['best_step']}",
              f"- wall time: {summary['wall_seconds'] / 60:.1f} min on this machine "
              f"({chain_seconds(train_config, summary) / 60:.1f} min with pretraining and every "
              f"stage; {platform.machine()}, {os.cpu_count()} cores, the threads as --threads "
              f"in the commands)",
              f"- parameters: {model.num_parameters(include_region_encoder=True):,} "
              f"({model.num_parameters():,} without the region CNN); weights "
              f"{weights.stat().st_size / 1e6:.1f} MB", "",
              "## Accuracy", "",
              f"On the merged data: validation {100 * summary['validation_accuracy']:.2f} %, "
              f"test {100 * summary['test_accuracy']:.2f} % at the best validation step "
              f"(the paper's protocol).", "",
              "Per domain, paper-sized test splits:", "",
              "| domain | n | accuracy [%] | TP | TN | FP | FN |", "|---|---|---|---|---|---|---|"]
    for domain, m, _ in rows:
        lines.append(f"| {domain} | {m['n']} | {100 * m['accuracy']:.2f} | {m['tp']} | "
                     f"{m['tn']} | {m['fp']} | {m['fn']} |")
    for domain, _, kinds in rows:
        lines += ["", f"By instruction kind, {domain}:", "", "| instructions | n | accuracy [%] |",
                  "|---|---|---|"]
        for group, m in sorted(kinds.items(), key=lambda kv: (kv[0] != "all", kv[0])):
            lines.append(f"| {group} | {m['n']} | {100 * m['accuracy']:.1f} |")
    lines += ["", "## Limits", "",
              "- Trained on generated scenes only: on real photos its probabilities are a demo "
              "of the tooling, not a measurement.",
              "- The vocabulary is all-MiniLM-L6-v2's uncased WordPiece; words outside it are "
              "split or become [UNK] (the viewer marks them)."]
    args.card.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.card}")
    write_results_section(args.results, args.card, train_config, summary, rows)
    if args.ship:
        if BUNDLED_DEMO.exists():
            shutil.rmtree(BUNDLED_DEMO)
        BUNDLED_DEMO.mkdir(parents=True)
        for name in KEEP:
            src = args.run / "best" / name
            (shutil.copytree if src.is_dir() else shutil.copy2)(src, BUNDLED_DEMO / name)
        print(f"shipped {args.run / 'best'} -> {BUNDLED_DEMO}")


def write_results_section(results: Path, card: Path, train_config: dict, summary: dict,
                          rows: list) -> None:
    """The demo model's figures in docs/results.md, against the issue's 95 % tabletop bar."""
    start, end = "<!-- demo:start -->", "<!-- demo:end -->"
    text = results.read_text()
    if text.count(start) != 1 or text.count(end) != 1:
        raise SystemExit(f"{results} needs one {start} ... {end} section")
    section = [start, "",
               f"The shipped model ([{card.name}]({card.name}) has every command, from the data "
               "to the pretraining):", "", "```bash", train_config.get("command") or "", "```", "",
               f"Last stage {summary['steps']} steps, {summary['wall_seconds'] / 60:.1f} min "
               f"(pretraining and every stage: {chain_seconds(train_config, summary) / 60:.1f} "
               f"min on this machine); best "
               f"validation {100 * summary['validation_accuracy']:.2f} % at step "
               f"{summary['best_step']}, test {100 * summary['test_accuracy']:.2f} % there "
               f"(both domains together: {summary['sizes']['validation']:,} validation and "
               f"{summary['sizes']['test']:,} test samples). Per domain, on the paper-sized test "
               "splits:", "",
               "| domain | n | test accuracy [%] | TP | TN | FP | FN |",
               "|---|---|---|---|---|---|---|"]
    for domain, m, _ in rows:
        section.append(f"| {domain} | {m['n']} | {100 * m['accuracy']:.2f} | {m['tp']} | "
                       f"{m['tn']} | {m['fp']} | {m['fn']} |")
    tabletop = [m["accuracy"] for domain, m, _ in rows if domain == "tabletop"]
    if tabletop:
        verdict = "meets" if tabletop[0] >= 0.95 else "falls short of"
        section += ["", f"On `tabletop` this {verdict} the 95 % the training issue asks for "
                    f"({100 * tabletop[0]:.2f} %)."]
    section += ["", end]
    before, rest = text.split(start)
    results.write_text(before + "\n".join(section) + rest.split(end, 1)[1])
    print(f"wrote the demo section of {results}")


def chain_seconds(train_config: dict, summary: dict) -> float:
    """Wall time of a run and of every run it started from (--init, recursively)."""
    total = summary["wall_seconds"]
    init = train_config["train"].get("init")
    while init:
        path = Path(init)
        if (path / "pretrain_config.json").is_file():
            return total + json.loads((path / "summary.json").read_text())["wall_seconds"]
        if not (path.parent / "train_config.json").is_file():
            return total
        total += json.loads((path.parent / "summary.json").read_text())["wall_seconds"]
        init = json.loads((path.parent / "train_config.json").read_text())["train"].get("init")
    return total


def domain_folders(folder: Path) -> list[Path]:
    """The single-domain folders a (merged) generated folder is made of."""
    synth = json.loads((folder / "synth.json").read_text())
    if synth["domain"] != "mixed":
        return [folder]
    return [Path(c["path"]) for c in synth["components"]]


def data_folders(train_config: dict) -> list[str]:
    """Every data folder behind the run, earliest first: pretraining corpora, earlier stages."""
    init = train_config["train"].get("init")
    earlier: list[str] = []
    if init and (Path(init) / "pretrain_config.json").is_file():
        earlier = json.loads((Path(init) / "pretrain_config.json").read_text())["data"]
    elif init and (Path(init).parent / "train_config.json").is_file():
        earlier = data_folders(json.loads((Path(init).parent / "train_config.json").read_text()))
    return earlier + [train_config["data"]]


def is_training_run(train_config: dict) -> bool:
    init = train_config["train"].get("init")
    return bool(init) and (Path(init).parent / "train_config.json").is_file()


def data_commands(folder: Path) -> list[str]:
    """The `tdu synth` (and `tdu data merge`) commands that rebuild a generated folder."""
    synth = json.loads((folder / "synth.json").read_text())
    if synth["domain"] != "mixed":
        return [f"tdu synth --domain {synth['domain']} --out {folder} --images "
                f"{synth['images']} --seed {synth['seed']} --workers 2"]
    parts = domain_folders(folder)
    return [line for part in parts for line in data_commands(part)] + [
        f"tdu data merge {' '.join(map(str, parts))} --out {folder}"]


def init_lines(init: str | None) -> list[str]:
    """The runs the training started from (--init, recursively), as recorded in their folders:
    a pretraining run, or a checkpoint of an earlier training run."""
    if not init:
        return []
    path = Path(init)
    if (path / "pretrain_config.json").is_file():
        config = json.loads((path / "pretrain_config.json").read_text())
        summary = path / "summary.json"
        wall = (f", {json.loads(summary.read_text())['wall_seconds'] / 60:.1f} min"
                if summary.is_file() else "")
        return ["Pretraining (the region CNN learns kinds and colours on separate images; "
                f"{config['pretrain']['steps']} steps{wall}):", "", "```bash",
                config.get("command") or "(command not recorded)", "```", ""]
    run = path.parent
    if (run / "train_config.json").is_file():
        config = json.loads((run / "train_config.json").read_text())
        start = read_meta(path)["extra"]
        return init_lines(config["train"].get("init")) + [
            f"Training, earlier stage; the next stage starts from its `{path.name}/` checkpoint "
            f"(step {start['step']}: validation {100 * start['validation']['accuracy']:.2f} %, "
            f"test {100 * start['test']['accuracy']:.2f} % on that stage's data):", "",
            "```bash", config.get("command") or "(command not recorded)", "```", ""]
    return [f"Started from `{init}` (a checkpoint whose run is not recorded here).", ""]


if __name__ == "__main__":
    main()
