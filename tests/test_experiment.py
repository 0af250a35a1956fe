"""`tdu experiment table2` end to end on a tiny budget: every method trains, the report has
every cell, a second invocation reads the finished runs instead of retraining them, and one
with other settings refuses to reuse them."""

import json
import re
from dataclasses import replace

import pytest

from core_model.training.experiment import METHODS, ExperimentConfig, run_table2

from .test_train import MICRO


@pytest.mark.slow
def test_table2_runs_every_method_and_writes_the_report(tmp_path, monkeypatch):
    import core_model.training.experiment as experiment
    real_make_config = experiment.make_config
    monkeypatch.setattr(experiment, "make_config",
                        lambda name, **kw: real_make_config(name, **{**MICRO, **kw}))
    report = tmp_path / "results.md"
    report.write_text("# Results\n\nkept by hand\n")
    cfg = replace(ExperimentConfig(), domains=("room",), seeds=2, steps=4, eval_every=4,
                  batch_size=8, pretrain_steps=3, detector_steps=3,
                  domain_detector_steps=2, data_root=tmp_path / "data",
                  out=tmp_path / "runs", report=report, images={"room": 16},
                  pretrain_images={"room": 6},
                  sizes={"room": {"train": 40, "validation": 16, "test": 16}}, workers=1)
    run_table2(cfg, "tdu experiment table2 (test)", progress=False)
    text = report.read_text()
    assert text.startswith("# Results\n\nkept by hand\n")
    for method in METHODS.values():
        row = next(line for line in text.splitlines() if line.startswith(f"| {method.label} |"))
        assert re.search(r"\| \d+\.\d ± \d+\.\d \|$", row), row
    assert "| TP |" in text and "| all |" in text
    finished = sorted(p.stat().st_mtime for p in (tmp_path / "runs").rglob("summary.json"))
    run_table2(cfg, "tdu experiment table2 (test)", progress=False)
    assert sorted(p.stat().st_mtime for p in (tmp_path / "runs").rglob("summary.json")) == finished
    assert text.count("<!-- table2:start -->") == 1
    assert report.read_text().count("<!-- table2:start -->") == 1
    assert "ITM alone (every ITM negative from the pair's own image, no OT)" in text
    for changed in (replace(cfg, augment_detector=True), replace(cfg, lr=1e-3),
                    replace(cfg, itm_hard_negatives=0.5), replace(cfg, pretrain_mix={"itm": 2, "mlm": 1})):
        with pytest.raises(ValueError, match="other settings"):
            run_table2(changed, "tdu experiment table2 (test)", progress=False)
    assert sorted(p.stat().st_mtime for p in (tmp_path / "runs").rglob("summary.json")) == finished


@pytest.mark.slow
def test_table2_runs_domains_side_by_side(tmp_path):
    """--jobs 2: each domain in its own (spawned) process after the shared stages; a second
    invocation in one process reads every run they finished."""
    config = tmp_path / "micro.json"
    config.write_text(json.dumps({"preset": "demo", "model": MICRO}))
    report = tmp_path / "results.md"
    cfg = replace(ExperimentConfig(), domains=("room", "tabletop"), seeds=2,
                  methods=("no-pretraining", "full"), config=str(config), steps=4, eval_every=4,
                  batch_size=8, pretrain_steps=3, detector_steps=3, domain_detector_steps=2,
                  data_root=tmp_path / "data", out=tmp_path / "runs", report=report,
                  images={"room": 12, "tabletop": 8}, pretrain_images={"room": 6},
                  sizes={d: {"train": 40, "validation": 16, "test": 16}
                         for d in ("room", "tabletop")}, workers=1)
    run_table2(cfg, "tdu experiment table2 --jobs 2 (test)", progress=False, jobs=2)
    assert "2 domains side by side, and reused 0 of the 12" in report.read_text()
    for d in cfg.domains:
        for key in cfg.methods:
            for seed in range(cfg.seeds):
                assert (tmp_path / "runs" / d / key / f"seed{seed}" / "summary.json").is_file()
    header = next(line for line in report.read_text().splitlines()
                  if line.startswith("| Method |"))
    assert header == "| Method | room | tabletop |"
    run_table2(cfg, "tdu experiment table2 (test)", progress=False)
    assert "reused 12 of the 12 stages and runs" in report.read_text()
    # the small domain gets more seeds; only its new runs train
    more = replace(cfg, seeds={"room": 3, "tabletop": 2})
    run_table2(more, "tdu experiment table2 --seeds room:3,tabletop:2 (test)", progress=False)
    text = report.read_text()
    assert "seeds per cell: 3 on room, 2 on tabletop" in text and "reused 12 of the 14" in text
    assert "| Method | room (3 seeds) | tabletop (2 seeds) |" in text
    assert (tmp_path / "runs" / "room" / "full" / "seed2" / "summary.json").is_file()
    assert not (tmp_path / "runs" / "tabletop" / "full" / "seed2").exists()
