"""Ship a trained run as the package's demo model and write its model card from the run itself.

    python scripts/make_demo_card.py --run runs/demo --ship

Evaluates RUN/best on the test split (paper-sized) of each domain its data merges, by the paper's
per-pair metric and by top-1 (is the best box over the scene's detector regions the target?),
copies RUN/best into
core_model/demo_model (with --ship), and writes docs/demo-model.md. Every figure in the card is
read from the run folder or computed here.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core_model.data.dataset import MLUFIDataset
from core_model.data.spelling import LEXICON_FILE, SpellingFix
from core_model.model.checkpoint import load_checkpoint, read_meta
from core_model.model.paths import BUNDLED_DEMO
from core_model.scoring.evaluate import accuracy_by_kind, confusion, predict
from core_model.scoring.referring import score_scenes, summarize
from core_model.scoring.scorer import Scorer

KEEP = ("config.json", "model.safetensors", "tokenizer", LEXICON_FILE)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", type=Path, required=True,
                   help="a `tdu train` run folder (summary.json, train_config.json, best/)")
    p.add_argument("--ship", action="store_true", help="copy RUN/best into the package")
    p.add_argument("--card", type=Path, default=Path("docs/demo-model.md"),
                   help="the model card to write")
    p.add_argument("--results", type=Path, default=Path("docs/results.md"),
                   help="its demo section (between the demo markers) is rewritten")
    args = p.parse_args()

    summary = json.loads((args.run / "summary.json").read_text())
    train_config = json.loads((args.run / "train_config.json").read_text())
    model, tokenizer, meta = load_checkpoint(args.run / "best")
    seed = meta["extra"]["train_config"]["data_seed"]
    # read as `tdu eval` reads: typos mended when the run wrote a lexicon
    spelling = SpellingFix.of_checkpoint(args.run / "best", tokenizer.whole_words())
    rows = []
    for folder in domain_folders(Path(train_config["data"])):
        domain = json.loads((folder / "synth.json").read_text())["domain"]
        ds = MLUFIDataset(folder, "test", model.config, tokenizer, size="paper", seed=seed,
                          progress=False, spelling=spelling)
        probs = predict(model, ds)
        m = confusion(np.array([s.label for s in ds.samples]), probs > 0.5)
        kinds = accuracy_by_kind(ds.samples, probs)
        scenes = score_scenes(Scorer(model, tokenizer, meta=meta, spelling=spelling), ds,
                              split="test",
                              checkpoint=str(args.run / "best"), progress=False, boxes=False)
        rows.append((domain, m, kinds, summarize(scenes)))

    weights = args.run / "best" / "model.safetensors"
    previous = (shipped_before(args.card.read_text())
                if starts_from_bundled_demo(train_config) else None)
    if previous is not None and BUNDLED_DEMO.is_dir() and \
            (BUNDLED_DEMO / "model.safetensors").read_bytes() == weights.read_bytes():
        previous = previous.without_last_stage(summary["wall_seconds"])   # the card's own run
    chain_wall = chain_seconds(train_config, summary) + (previous.seconds if previous else 0)
    lines = [
        "# The shipped demo model", "",
        "Target-dependent UNITER in the `demo` configuration, trained on tdu's generated "
        "benchmark (both domains in one folder), shipped in `core_model/demo_model/` and opened "
        "by `Scorer.default()` and `tdu-viewer`. This card is written by "
        "`python scripts/make_demo_card.py --run RUN --ship`.", "",
        (f"Before the model reads an instruction, typos are mended against `{LEXICON_FILE}`, "
         f"the {len(spelling.words)} words its training instructions use at least 20 times "
         f"(`core_model/data/spelling.py`); the figures below read the test instructions so."
         if spelling else f"This run has no `{LEXICON_FILE}`: instructions are read as "
         f"written."), "",
        "## How it was made", "",
        "Data (deterministic for its seed):", "", "```bash"]
    lines += dict.fromkeys([*(previous.data if previous else []),
                            *(line for folder in data_folders(train_config)
                              for line in data_commands(Path(folder)))])
    lines += ["```", ""]
    lines += init_lines(train_config, previous)
    lines += ["Training" + (", last stage:" if is_training_run(train_config) or previous
                            else ":"), "",
              "```bash",
              train_config.get("command") or "(command not recorded)",
              *train_config.get("resumed", []), "```", "",
              f"- detector simulation and negative draw seed (`--data-seed`): {seed}",
              f"- samples: {summary['sizes']}",
              f"- steps: {summary['steps']}, best validation at step {summary['best_step']}"
              f"{selected_by(summary)}",
              f"- wall time: {summary['wall_seconds'] / 60:.1f} min on this machine "
              f"({chain_wall / 60:.1f} min with pretraining and every "
              f"stage; {platform.machine()}, {os.cpu_count()} cores, the threads as --threads "
              f"in the commands)",
              f"- parameters: {model.num_parameters(include_region_encoder=True):,} "
              f"({model.num_parameters():,} without the region CNN); weights "
              f"{weights.stat().st_size / 1e6:.1f} MB", "",
              "## Accuracy", "",
              f"On the merged data: validation {100 * summary['validation_accuracy']:.2f} %, "
              f"test {100 * summary['test_accuracy']:.2f} % at the best validation step "
              f"(the paper's protocol).", "",
              "Per domain, paper-sized test splits: the paper's per-pair accuracy (each "
              "candidate against one negative, p > 0.5) and top-1 (per instruction, is the "
              "argmax over every detector region of the scene the target, IoU >= 0.5):", "",
              "| domain | n | accuracy [%] | TP | TN | FP | FN | instructions | top-1 [%] | "
              "regions > 0.5 |", "|---|---|---|---|---|---|---|---|---|---|"]
    for domain, m, _, top in rows:
        lines.append(f"| {domain} | {m['n']} | {100 * m['accuracy']:.2f} | {m['tp']} | "
                     f"{m['tn']} | {m['fp']} | {m['fn']} | {top['all']['n']} | "
                     f"{100 * top['all']['detector']:.2f} | "
                     f"{top['all']['detector_above_half']:.2f} |")
    for domain, _, kinds, top in rows:
        lines += ["", f"By instruction kind, {domain}:", "",
                  "| instructions | n | accuracy [%] | instructions (top-1) | top-1 [%] |",
                  "|---|---|---|---|---|"]
        for group in sorted(set(kinds) | set(top), key=lambda g: (g != "all", g)):
            pair, best = kinds.get(group), top.get(group)
            cells = [str(pair["n"]), f"{100 * pair['accuracy']:.1f}"] if pair else ["-", "-"]
            cells += [str(best["n"]), f"{100 * best['detector']:.1f}"] if best else ["-", "-"]
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
    lines += ["", "## Limits", "",
              "- Trained on generated scenes only: on real photos its probabilities are a demo "
              "of the tooling, not a measurement.",
              "- The vocabulary is all-MiniLM-L6-v2's uncased WordPiece; words outside it are "
              "split or become [UNK] (the viewer marks them)."]
    args.card.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.card}")
    write_results_section(args.results, args.card, train_config, summary, chain_wall, rows)
    if args.ship:
        if BUNDLED_DEMO.exists():
            shutil.rmtree(BUNDLED_DEMO)
        BUNDLED_DEMO.mkdir(parents=True)
        for name in KEEP:
            src = args.run / "best" / name
            if src.exists():         # a run too small for a lexicon ships without one
                (shutil.copytree if src.is_dir() else shutil.copy2)(src, BUNDLED_DEMO / name)
        print(f"shipped {args.run / 'best'} -> {BUNDLED_DEMO}")


def write_results_section(results: Path, card: Path, train_config: dict, summary: dict,
                          chain_wall: float, rows: list) -> None:
    """The demo model's figures in docs/results.md, against the issue's 95 % tabletop bar."""
    start, end = "<!-- demo:start -->", "<!-- demo:end -->"
    text = results.read_text()
    if text.count(start) != 1 or text.count(end) != 1:
        raise SystemExit(f"{results} needs one {start} ... {end} section")
    section = [start, "",
               f"The shipped model ([{card.name}]({card.name}) has every command, from the data "
               "to the pretraining):", "", "```bash", train_config.get("command") or "",
               *train_config.get("resumed", []), "```", "",
               f"Last stage {summary['steps']} steps, {summary['wall_seconds'] / 60:.1f} min "
               f"(pretraining and every stage: {chain_wall / 60:.1f} "
               f"min on this machine); best "
               f"validation {100 * summary['validation_accuracy']:.2f} % at step "
               f"{summary['best_step']}{selected_by(summary)}, test "
               f"{100 * summary['test_accuracy']:.2f} % there "
               f"(both domains together: {summary['sizes']['validation']:,} validation and "
               f"{summary['sizes']['test']:,} test samples). Per domain, on the paper-sized test "
               "splits:", "",
               "| domain | n | test accuracy [%] | TP | TN | FP | FN | top-1 [%] |",
               "|---|---|---|---|---|---|---|---|"]
    for domain, m, _, top in rows:
        section.append(f"| {domain} | {m['n']} | {100 * m['accuracy']:.2f} | {m['tp']} | "
                       f"{m['tn']} | {m['fp']} | {m['fn']} | "
                       f"{100 * top['all']['detector']:.2f} ({top['all']['n']} instructions) |")
    tabletop = [m["accuracy"] for domain, m, _, _ in rows if domain == "tabletop"]
    if tabletop:
        verdict = "meets" if tabletop[0] >= 0.95 else "falls short of"
        section += ["", f"On `tabletop` this {verdict} the 95 % the training issue asks for "
                    f"({100 * tabletop[0]:.2f} %)."]
    section += ["", end]
    before, rest = text.split(start)
    results.write_text(before + "\n".join(section) + rest.split(end, 1)[1])
    print(f"wrote the demo section of {results}")


def selected_by(summary: dict) -> str:
    """How the run picked its best step, where not by the paper's per-pair accuracy."""
    if summary.get("selected_by") != "top1":
        return ""
    return (f" (picked by `--select top1`: at that step the best detector region is the "
            f"target for {100 * summary['validation_top1']:.2f} % of the validation "
            f"instructions)")


@dataclass(frozen=True)
class Stage:
    """A run the training started from: "pretrain", "train" (a checkpoint of an earlier training
    run) or "unknown" (a checkpoint whose run is not recorded here)."""
    kind: str
    init: Path
    config: dict | None = None
    summary: dict | None = None


def earlier_stages(train_config: dict) -> list[Stage]:
    """The --init chain behind a training run, earliest first, as recorded in the run folders."""
    init = (train_config.get("train") or train_config["pretrain"]).get("init")
    if not init:
        return []
    path = Path(init)
    for kind, run, name in (("pretrain", path, "pretrain_config.json"),
                            ("train", path.parent, "train_config.json")):
        if (run / name).is_file():
            config = json.loads((run / name).read_text())
            summary = (json.loads((run / "summary.json").read_text())
                       if (run / "summary.json").is_file() else None)
            stage = Stage(kind, path, config, summary)
            return earlier_stages(config) + [stage]
    return [Stage("unknown", path)]


@dataclass(frozen=True)
class ShippedBefore:
    """What the card of the model shipped before says made it: a stage run with --init on the
    bundled model records no run folder to follow, so its history comes from that card."""
    data: list[str]
    stages: list[str]
    seconds: float

    def without_last_stage(self, seconds: float) -> ShippedBefore:
        """The history before its last stage: for a card rewritten from the run it describes
        (shipped already), whose stage would otherwise be listed twice."""
        last = max(i for i, line in enumerate(self.stages) if line.startswith("Training"))
        return ShippedBefore(self.data, self.stages[:last], self.seconds - seconds)


def starts_from_bundled_demo(train_config: dict) -> bool:
    """Whether the earliest stage behind the run is the bundled model (before this card)."""
    stages = earlier_stages(train_config)
    return bool(stages) and stages[0].kind == "unknown" and is_bundled(stages[0].init)


def is_bundled(path: Path) -> bool:
    return path.resolve() == BUNDLED_DEMO.resolve()


def shipped_before(card: str) -> ShippedBefore:
    """The data commands, every stage and the total wall time from the current card, its last
    stage relabelled as the one that made the bundled model this run started from."""
    made = card.split("## How it was made", 1)[1].split("- detector simulation", 1)[0]
    data_block, stages = made.split("```bash", 1)[1].split("```", 1)
    minutes = re.search(r"\(([\d.]+) min with pretraining and every stage", card)
    if minutes is None:
        raise SystemExit("the current card gives no total wall time to carry over")
    # each stage that started from the bundled model was itself shipped (cards before the
    # "last stage" label called such a stage just "Training:")
    stages = re.sub(r"^Training(, last stage)?:$", "Training, the stage that made the model "
                    "shipped before (then in `core_model/demo_model/`, the next command's "
                    "--init):", stages.strip(), flags=re.M)
    return ShippedBefore([line for line in data_block.strip().splitlines() if line],
                         stages.splitlines() + [""], float(minutes.group(1)) * 60)


def chain_seconds(train_config: dict, summary: dict) -> float:
    """Wall time of a run and of every run it started from."""
    return summary["wall_seconds"] + sum(s.summary["wall_seconds"]
                                         for s in earlier_stages(train_config) if s.summary)


def domain_folders(folder: Path) -> list[Path]:
    """The single-domain folders a (merged) generated folder is made of."""
    synth = json.loads((folder / "synth.json").read_text())
    if synth["domain"] != "mixed":
        return [folder]
    return [Path(c["path"]) for c in synth["components"]]


def data_folders(train_config: dict) -> list[str]:
    """Every data folder behind the run, earliest first: pretraining corpora, earlier stages."""
    earlier = [folder for stage in earlier_stages(train_config) if stage.config
               for folder in (stage.config["data"] if stage.kind == "pretrain"
                              else [stage.config["data"]])]
    return earlier + [train_config["data"]]


def is_training_run(train_config: dict) -> bool:
    stages = earlier_stages(train_config)
    return bool(stages) and stages[-1].kind == "train"


def data_commands(folder: Path) -> list[str]:
    """The `tdu synth` (and `tdu data merge`) commands that rebuild a generated folder."""
    synth = json.loads((folder / "synth.json").read_text())
    if synth["domain"] != "mixed":
        return [f"tdu synth --domain {synth['domain']} --out {folder} --images "
                f"{synth['images']} --seed {synth['seed']} --workers 2"]
    parts = domain_folders(folder)
    return [line for part in parts for line in data_commands(part)] + [
        f"tdu data merge {' '.join(map(str, parts))} --out {folder}"]


def init_lines(train_config: dict, previous: ShippedBefore | None = None) -> list[str]:
    """The runs the training started from (--init, recursively): a pretraining run, or a
    checkpoint of an earlier training run; the bundled model's own history from `previous`."""
    lines: list[str] = []
    for stage in earlier_stages(train_config):
        if previous is not None and stage.kind == "unknown" and is_bundled(stage.init):
            lines += previous.stages
            continue
        command = ["```bash", (stage.config or {}).get("command") or "(command not recorded)",
                   "```", ""]
        if stage.kind == "pretrain":
            wall = f", {stage.summary['wall_seconds'] / 60:.1f} min" if stage.summary else ""
            mix = stage.config["pretrain"]["mix"]
            what = ("the region CNN learns to name kinds and colours" if set(mix) == {"rac"}
                    else "tasks " + ", ".join(f"{k}:{v:g}" for k, v in mix.items()))
            lines += [f"Pretraining ({what}; {stage.config['pretrain']['steps']} steps{wall}):",
                      "", *command]
        elif stage.kind == "train":
            start = read_meta(stage.init)["extra"]
            lines += [f"Training, earlier stage; the next stage starts from its "
                      f"`{stage.init.name}/` checkpoint (step {start['step']}: validation "
                      f"{100 * start['validation']['accuracy']:.2f} %, test "
                      f"{100 * start['test']['accuracy']:.2f} % on that stage's data):", "",
                      *command]
        else:
            lines += [f"Started from `{stage.init}` (a checkpoint whose run is not recorded "
                      "here).", ""]
    return lines


if __name__ == "__main__":
    main()
