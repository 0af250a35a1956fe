"""`tdu-viewer --data ...` in headless Chromium: a click on a ranked row selects its box, a
reliability bin of the Calibration folder filters the samples, and with `--failures --labels
...` keys and buttons step and label, and the label the page says it saved is the row in
SQLite."""

import re
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np
import pytest

from core_model.scoring.calibration import confidence_bins, reliability
from core_model.scoring.predictions import read_predictions
from viewer.browse import bin_labels, bin_range

from .test_viewer_browser import ARGS, CHROMIUM, choose, wait_for
from .test_viewer_dataset import one_thread, run  # noqa: F401  (module fixtures)

pytestmark = pytest.mark.browser
NOTE_INPUT = "xpath=//label[normalize-space()='Note']/ancestor::*[.//input][1]//input"


def rows(path) -> list[tuple]:
    if not path.exists():
        return []
    with sqlite3.connect(path) as conn:
        return conn.execute("SELECT sample_id, category, note, client FROM label_events "
                            "ORDER BY id").fetchall()


@contextmanager
def serving(files, *extra: str):
    """Dataset mode as a user starts it on `run`'s files; yields the printed URL, with its
    token."""
    data, ckpt, preds = files
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "viewer.cli", "--data", str(data), "--split",
                             "test", "--checkpoint", str(ckpt), "--predictions", str(preds),
                             *extra, "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        while line and "tdu-viewer: serving" not in line:
            line = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/" in line, proc.stderr.read()
        yield line.split(" at ")[-1].strip()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)


@pytest.fixture()
def served(run, tmp_path):  # noqa: F811
    """The labelling page, and the failures in the order it shows them."""
    labels = tmp_path / "labels.sqlite"
    failures = [r for r in read_predictions(run[2]) if r.outcome in ("FP", "FN")]
    with serving(run, "--failures", "--labels", str(labels)) as url:
        yield url, labels, failures


def test_label_failures_with_keys_and_buttons(served):
    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"browser tests need Debian's chromium at {CHROMIUM}")
    from playwright.sync_api import sync_playwright
    url, labels, failures = served
    first, second = failures[0].id, failures[1].id
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(url)
        page.get_by_role("button", name="Save label (Enter)").wait_for(timeout=60_000)

        def showing(sample_id: str) -> bool:
            return f"<b>{sample_id}</b> in " in page.content()

        assert wait_for(lambda: showing(first))
        assert f"1 of {len(failures)}" in page.content()
        page.keyboard.press("n")                                 # next
        assert wait_for(lambda: showing(second)), "N did not step"
        page.keyboard.press("2")                                 # AE
        assert wait_for(lambda: "<b>AE</b> chosen, <b>not saved</b>" in page.content())
        assert rows(labels) == []
        page.keyboard.press("Enter")                             # save
        assert wait_for(lambda: f"Saved <b>AE</b> for {second}" in page.content())
        [(sample, category, note, client)] = rows(labels)
        assert (sample, category, note) == (second, "AE", "")
        assert client.startswith("tdu-viewer tab ")
        assert wait_for(lambda: f"1 of {len(failures)}</span> failures labelled"
                        in page.content())

        page.get_by_role("button", name="Previous (P)").click()
        assert wait_for(lambda: showing(first))
        page.get_by_role("button", name="3 · OOV: Out-of-vocabulary word").click()
        note = page.locator(NOTE_INPUT)
        note.click()
        note.press_sequentially("no pun", delay=20)              # keys in a field: no hotkeys
        time.sleep(0.5)
        assert showing(first)
        page.get_by_role("button", name="Save label (Enter)").click()
        assert wait_for(lambda: f"Saved <b>OOV</b> for {first}" in page.content())
        assert rows(labels)[1][:3] == (first, "OOV", "no pun")
        page.keyboard.press("Enter")          # focus on the Save button: still one save
        assert wait_for(lambda: "Already saved" in page.content())
        assert len(rows(labels)) == 2
        browser.close()


def test_a_click_on_a_ranked_row_selects_that_box(run):  # noqa: F811
    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"browser tests need Debian's chromium at {CHROMIUM}")
    from playwright.sync_api import sync_playwright
    first = read_predictions(run[2])[0]
    with serving(run) as url, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(url)
        rows = page.get_by_role("button", name=re.compile(r"^\d+\. region \d+ · p="))
        rows.first.wait_for(timeout=60_000)
        assert wait_for(lambda: f"<b>{first.id}</b> in " in page.content())
        assert "top-1: <b class=\"tdu-top1\">" in page.content()
        labels = rows.all_inner_texts()
        regions = [int(re.match(r"\d+\. region (\d+)", t)[1]) for t in labels]
        assert sorted(regions) == list(range(len(regions)))
        other = next(k for k in regions if k != first.cand_idx)
        assert f"Candidate <b>region {first.cand_idx}</b>" in page.content()
        page.get_by_role("button", name=re.compile(rf"^\d+\. region {other} · p=")).click()
        assert wait_for(lambda: f"Candidate <b>region {other}</b>" in page.content()), \
            "the attention panel did not follow the row"
        assert f"attention of <b>region {other}</b> (ringed)" in page.content()
        assert f"candidate <b>r{first.cand_idx}</b> (blue)" in page.content()
        browser.close()


def test_a_reliability_bin_filters_the_samples(run):  # noqa: F811
    """Picking a bar of the Calibration folder's diagram shows only that bin's samples."""
    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"browser tests need Debian's chromium at {CHROMIUM}")
    from playwright.sync_api import sync_playwright
    records = read_predictions(run[2])
    p = np.array([r.p for r in records])
    bins = confidence_bins(p)
    labels = bin_labels(reliability(p, np.array([r.label for r in records])))
    label, k = min(((lab, k) for lab, k in labels.items() if k is not None),
                   key=lambda item: int(np.sum(bins == item[1])))
    inside = [r for r, b in zip(records, bins, strict=True) if b == k]
    assert 0 < len(inside) < len(records)
    with serving(run) as url, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(url)
        page.get_by_role("button", name="Go to id").wait_for(timeout=60_000)
        assert wait_for(lambda: f"1 of {len(records)}</b>" in page.content())
        page.get_by_text("Calibration", exact=True).click()
        choose(page, "Confidence bin", label)
        assert wait_for(lambda: f"1 of {len(inside)}</b> (all, confidence {bin_range(k)}"
                        in page.content()), "the bin did not filter the samples"
        assert f"<b>{inside[0].id}</b> in " in page.content()
        if len(inside) > 1:
            page.keyboard.press("n")
            assert wait_for(lambda: f"<b>{inside[1].id}</b> in " in page.content())
        browser.close()
