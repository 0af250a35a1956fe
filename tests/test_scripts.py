"""The scripts/ research and screenshot scripts run as written, on tiny inputs, and say what
they should: generated images from `tdu synth`, a two-step tiny `tdu train` run, and the bundled
demo model."""

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from core_model.model.paths import BUNDLED_DEMO

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"
TINY_CNN = ["--config", "tiny", "--set", "region_features=cnn", "--set", "feature_dim=32",
            "--set", "crop_size=16", "--set", "cnn_channels=[8,16]"]


def run(*args: str | Path, cwd: Path, timeout: float = 120) -> str:
    """Run a command as a user would, on one thread (the inputs are tiny and the cores may be
    busy); its stdout, or a failure showing both streams."""
    out = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                         timeout=timeout, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


def script(name: str, *args: str | Path, cwd: Path, timeout: float = 120) -> str:
    return run(sys.executable, SCRIPTS / name, *args, cwd=cwd, timeout=timeout)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("scripts")


@pytest.fixture(scope="module")
def data(work) -> Path:
    """Four generated tabletop images: two to train on, one to validate, one to test."""
    out = work / "tabletop"
    run(sys.executable, "-m", "core_model.cli", "synth", "--domain", "tabletop", "--out", out,
        "--images", "4", "--split-fractions", "0.5,0.25,0.25", "--quiet", cwd=work)
    return out


@pytest.fixture(scope="module")
def tiny_run(work, data) -> Path:
    """Two steps of a tiny model with a small region CNN: a run folder as `tdu train` writes."""
    out = work / "run"
    run(sys.executable, "-m", "core_model.cli", "train", "--data", data, *TINY_CNN, "--out", out,
        "--steps", "2", "--batch-size", "4", "--eval-every", "2", "--sizes", "all",
        "--threads", "1", "--no-progress", cwd=work)
    return out


@pytest.mark.parametrize("name", sorted(p.name for p in SCRIPTS.glob("*.py")
                                         if '__name__ == "__main__"' in p.read_text()))
def test_every_script_explains_itself(name, tmp_path):
    """`--help` imports the script and everything it imports, and describes it
    (scripts/browser_shot.py is the screenshot scripts' shared module, not a script: their
    --help imports it)."""
    out = script(name, "--help", cwd=tmp_path)
    first = (SCRIPTS / name).read_text().split('"""')[1].splitlines()[0]
    assert out.startswith(f"usage: {name}"), out
    assert " ".join(first.split()) in " ".join(out.split()), out


@pytest.mark.slow
def test_make_synth_figures_draws_posterised_scenes_of_both_domains(tmp_path):
    out = script("make_synth_figures.py", "--out", tmp_path / "figs", "--count", "1",
                 cwd=tmp_path)
    figures = sorted((tmp_path / "figs").glob("*.png"))
    assert [f.name for f in figures] == ["room_1.png", "tabletop_1.png"], out
    images = [cv2.imread(str(f)) for f in figures]
    for image in images:
        assert image.shape[1] == 512 and image.shape[0] > 300
        assert (image % 8 == 4).all()        # 32 levels per channel, so the PNGs stay small
    assert not np.array_equal(images[0][:300], images[1][:300])


def test_probe_region_encoder_reads_kind_and_colour_off_the_features(data, tmp_path):
    camera = tmp_path / "camera"
    run(sys.executable, "-m", "core_model.cli", "data", "perturb", data, "--kind", "camera",
        "--out", camera, cwd=tmp_path)
    out = script("probe_region_encoder.py", "--train", data, "--test", data, camera,
                 cwd=tmp_path)
    rows = re.findall(r"^\| (\S+).*? \| (\d+) \| ([\d.]+) \| ([\d.]+) \|$", out, re.M)
    assert [r[0] for r in rows] == [str(data), str(data), str(camera)], out
    fitted, clean, through = ([float(v) for v in r[2:]] for r in rows)
    assert fitted[0] > 90 and fitted[1] > 90, out      # a probe fits its own training boxes
    assert rows[1][1] == rows[2][1] and int(rows[1][1]) > 0   # the same objects, redrawn
    assert all(0 <= v <= 100 for v in clean + through), out


def test_spelling_restoration_counts_the_typod_instructions_given_back(data, tmp_path):
    out = script("spelling_restoration.py", "--checkpoint", BUNDLED_DEMO, "--data", data,
                 "--split", "train", "--seeds", "0", "1", cwd=tmp_path)
    counts = re.findall(r"^seed (\d): (\d+) of (\d+) instructions given back exactly", out, re.M)
    assert [c[0] for c in counts] == ["0", "1"], out
    # two images' instructions, each given a typo; most come back, never all (some typos
    # make another word)
    assert all(0 < int(back) < int(n) and int(n) >= 20 for _, back, n in counts), out


def test_top1_failures_sorts_every_wrong_best_box(tiny_run, data, tmp_path):
    top1 = tmp_path / "top1.jsonl"
    run(sys.executable, "-m", "core_model.cli", "eval", "--checkpoint", tiny_run, "--data", data,
        "--split", "test", "--size", "all", "--no-boxes", "--top1-out", top1, cwd=tmp_path)
    scenes = [json.loads(line) for line in top1.read_text().splitlines()]
    out = script("top1_failures.py", "--top1", top1, "--data", data, cwd=tmp_path)
    groups = re.findall(r"^(no context needed|needs context): (\d+) instructions, (\d+) wrong:"
                        r"(.*)$", out, re.M)
    assert [g[0] for g in groups] == ["no context needed", "needs context"], out
    assert sum(int(g[1]) for g in groups) == len(scenes)
    assert sum(int(g[2]) for g in groups) == sum(not s["detector"]["right"] for s in scenes)
    for _, _, wrong, reasons in groups:      # every failure has one reason
        assert sum(int(n) for n in re.findall(r" (\d+)(?:,|$)", reasons)) == int(wrong), out


@pytest.mark.slow
def test_probe_place_words_finds_the_demo_model_reads_the_box_words(data, tmp_path):
    out = script("probe_place_words.py", "--checkpoint", BUNDLED_DEMO, "--data", data,
                 "--split", "test", cwd=tmp_path)
    named = int(re.search(r"(\d+) targets named by their box", out).group(1))
    written = float(re.search(r"accepted \(p > 0.5\) as written: +([\d.]+)", out).group(1))
    swapped = float(re.search(r"accepted with another box named instead: ([\d.]+)", out).group(1))
    assert named > 0, out
    assert written > 0.8 and swapped < 0.2, out    # the place heads taught it the box words
    probes = re.findall(r"linear probe of the target token, (input|last layer): right half "
                        r"([\d.]+), lower half ([\d.]+)", out)
    assert [p[0] for p in probes] == ["input", "last layer"], out
    assert all(0 <= float(v) <= 1 for p in probes for v in p[1:]), out


@pytest.mark.slow
def test_swap_only_saddle_starts_an_untrained_model_at_chance(tiny_run, data, tmp_path):
    out = script("swap_only_saddle.py", "--checkpoint", tiny_run / "best", "--data", data,
                 "--steps", "2", "--pairs", "4", "--log-every", "1", "--eval-every", "2",
                 "--place-aux", "1", "--threads", "1", cwd=tmp_path)
    pairs = re.search(r"(\d+) swapped training pairs, (\d+) held out", out)
    assert pairs and int(pairs.group(1)) >= 4 and int(pairs.group(2)) > 0, out
    losses = [float(v) for v in re.findall(r"step \d+: match loss ([\d.]+)", out)]
    assert len(losses) == 2, out
    assert all(abs(loss - math.log(2)) < 0.1 for loss in losses), out   # the saddle's log 2
    held = re.search(r"held out: swapped rejected ([\d.]+), as written accepted ([\d.]+), "
                     r"ranked above its swap ([\d.]+)", out)
    assert held and all(0 <= float(v) <= 1 for v in held.groups()), out


@pytest.mark.slow
def test_make_demo_card_writes_the_card_and_the_results_section_from_the_run(tiny_run, tmp_path):
    card, results = tmp_path / "card.md", tmp_path / "results.md"
    results.write_text("# Results\n\nbefore\n\n<!-- demo:start -->\nold figures\n"
                       "<!-- demo:end -->\n\nafter\n")
    shipped = (BUNDLED_DEMO / "model.safetensors").stat().st_mtime_ns
    script("make_demo_card.py", "--run", tiny_run, "--card", card, "--results", results,
           cwd=tmp_path)
    summary = json.loads((tiny_run / "summary.json").read_text())
    command = json.loads((tiny_run / "train_config.json").read_text())["command"]
    text = card.read_text()
    assert text.startswith("# The shipped demo model")
    assert command in text and "tdu synth --domain tabletop" in text
    assert f"- steps: {summary['steps']}, best validation at step {summary['best_step']}" in text
    test_size = summary["sizes"]["test"]
    assert re.search(rf"^\| tabletop \| {test_size} \| [\d.]+ \|", text, re.M), text
    top1 = re.search(rf"^\| tabletop \| {test_size} \| [\d.]+ \|(?: \d+ \|){{5}} "
                     r"([\d.]+) \| ([\d.]+) \|$", text, re.M)
    assert top1 and 0 <= float(top1.group(1)) <= 100, text      # top-1 beside the pairs
    assert re.search(r"^\| all \| \d+ \| [\d.]+ \| \d+ \| [\d.]+ \|$", text, re.M), text
    section = results.read_text()
    assert section.startswith("# Results\n\nbefore\n\n<!-- demo:start -->")
    assert section.endswith("<!-- demo:end -->\n\nafter\n") and "old figures" not in section
    assert command in section and f"[{card.name}]({card.name})" in section
    assert (BUNDLED_DEMO / "model.safetensors").stat().st_mtime_ns == shipped   # no --ship


@pytest.mark.slow
@pytest.mark.browser
def test_screenshot_viewer_saves_the_page_with_the_scene(tmp_path):
    shot = tmp_path / "viewer.png"
    out = script("screenshot_viewer.py", "--out", shot, "--size", "900x600", cwd=tmp_path,
                 timeout=180)
    assert f"wrote {shot}" in out
    image = cv2.imread(str(shot))
    assert image.shape == (600, 900, 3)
    assert image.std() > 20      # a rendered page, not a blank one


@pytest.mark.browser
def test_screenshot_explain_saves_relevance_and_a_what_if(tmp_path):
    shot = tmp_path / "explain.png"
    out = script("screenshot_explain.py", "--out", shot, "--size", "900x600", cwd=tmp_path,
                 timeout=180)
    assert "masked '" in out and f"wrote {shot}" in out
    image = cv2.imread(str(shot))
    assert image.shape == (600, 900, 3)
    assert image.std() > 20


@pytest.mark.slow
@pytest.mark.browser
@pytest.mark.parametrize("name, says", [("screenshot_labelling.py", "model: "),
                                        ("screenshot_compare.py", "B: ")])
def test_dataset_mode_screenshots_save_the_page(tmp_path, name, says):
    """The labelling and compare pages, on their default generated split and models."""
    shot = tmp_path / "shot.png"
    out = script(name, "--out", shot, "--size", "900x600", cwd=tmp_path, timeout=400)
    assert says in out and f"wrote {shot}" in out
    image = cv2.imread(str(shot))
    assert image.shape == (600, 900, 3)
    assert image.std() > 20


def test_probe_synonym_neighbours_ranks_each_synonyms_kind(tmp_path):
    out = script("probe_synonym_neighbours.py", "--checkpoint", BUNDLED_DEMO, "--layer", "1",
                 cwd=tmp_path, timeout=300)
    rows = re.findall(r"^\| (\w+)[^|]*\((\d+)\) \| (.+?) \| (\d+)% \| ([\d.]+) \|$", out, re.M)
    assert [r[0] for r in rows] == ["training"] * 3 + ["paraphrase"] * 3, out
    assert all(int(r[1]) >= 10 and 0 <= int(r[3]) <= 100 and float(r[4]) < 20 for r in rows)
    # the text model's own table puts most training synonyms with their kind ("sack" -> bag)
    assert int(rows[1][3]) >= 50, out


def test_probe_attention_mass_gives_each_heads_share_on_the_compared_regions(tiny_run, data,
                                                                           tmp_path):
    out = script("probe_attention_mass.py", "--checkpoint", tiny_run, "--data", data,
                 "--split", "train", cwd=tmp_path)
    assert re.search(r"^\S+: \d+ samples; the compared regions are [\d.]+% of the context$",
                     out, re.M), out
    rows = [(float(a), float(b)) for a, b in
            re.findall(r"^\| \d \| \d \| ([\d.]+) \| ([\d.]+) \|$", out, re.M)]
    config = json.loads((tiny_run / "best" / "config.json").read_text())["model"]
    assert len(rows) == config["num_layers"] * config["num_heads"], out
    assert all(0 <= on <= every <= 1 for on, every in rows), out


def test_probe_attention_mass_reads_the_look_alikes_of_unsupervised_positives(tiny_run, data,
                                                                            tmp_path):
    out = script("probe_attention_mass.py", "--checkpoint", tiny_run, "--data", data,
                 "--split", "train", "--look-alikes", cwd=tmp_path)
    found = re.search(r"^\S+: (\d+) samples; the look-alike regions are ([\d.]+)% of the "
                      r"context$", out, re.M)
    assert found and int(found[1]) > 0 and 0 < float(found[2]) < 100, out
    rows = re.findall(r"^\| \d \| \d \| ([\d.]+) \| ([\d.]+) \|$", out, re.M)
    assert rows and all(0 <= float(a) <= float(b) <= 1 for a, b in rows), out


def test_probe_attention_mass_gives_a_pointers_row(tiny_run, data, tmp_path):
    """A model with a pointer (here grown on the tiny run, so it attends evenly) gets one more
    row, whose mass over all regions is the whole of its attention."""
    import dataclasses
    import shutil

    from core_model.model.checkpoint import load_checkpoint, read_meta, save_checkpoint
    from core_model.model.model import TargetDependentUniter
    from core_model.training.start import init_from
    folder = tmp_path / "pointer"
    shutil.copytree(tiny_run / "best", folder)
    model, tokenizer, _ = load_checkpoint(folder)
    grown = TargetDependentUniter(dataclasses.replace(model.config, pointer=4))
    init_from(grown, folder, tokenizer)
    save_checkpoint(folder, grown, tokenizer, extra=read_meta(folder)["extra"])
    out = script("probe_attention_mass.py", "--checkpoint", folder, "--data", data,
                 "--split", "train", cwd=tmp_path)
    found = re.findall(r"^\| pointer \|  \| ([\d.]+) \| ([\d.]+) \|$", out, re.M)
    assert len(found) == 1 and 0 <= float(found[0][0]) <= float(found[0][1]), out
    assert float(found[0][1]) == pytest.approx(1.0, abs=2e-3), out
