"""`tdu-viewer --compare` in headless Chromium: filter to "A right B wrong" and see both
models' p and rankings of the sample's scene side by side."""

import re
import shutil
import signal
import socket
import subprocess
import sys

import pytest

from core_model.scoring.compare import A_ONLY

from .test_viewer_browser import ARGS, CHROMIUM, choose, wait_for
from .test_viewer_compare import pair_run  # noqa: F401  (module fixtures)
from .test_viewer_dataset import one_thread, run  # noqa: F401

pytestmark = pytest.mark.browser


@pytest.fixture()
def served(pair_run):  # noqa: F811
    """Compare mode as a user starts it, on both checkpoints' predictions files."""
    data, (ckpt_a, preds_a), (ckpt_b, preds_b), comparison = pair_run
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "viewer.cli", "--data", str(data), "--split",
                             "test", "--checkpoint", str(ckpt_a), "--predictions", str(preds_a),
                             "--compare", str(ckpt_b), "--compare-predictions", str(preds_b),
                             "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    while line and "tdu-viewer: serving" not in line:
        line = proc.stdout.readline()
    assert f"http://127.0.0.1:{port}/" in line, proc.stderr.read()
    yield line.split(" at ")[-1].strip(), comparison
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)


def test_compare_mode_filters_to_a_right_b_wrong_and_shows_both_rankings(served):
    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"browser tests need Debian's chromium at {CHROMIUM}")
    from playwright.sync_api import sync_playwright
    url, comparison = served
    wanted = [p for p in comparison.pairs if p.cell == A_ONLY]
    first = wanted[0]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(url)
        page.get_by_role("button", name="Go to id").wait_for(timeout=60_000)
        assert wait_for(lambda: f"{A_ONLY} {len(wanted)}" in page.content())
        choose(page, "Show", f"{A_ONLY}: {len(wanted)}")
        assert wait_for(lambda: f"<b>{first.id}</b> in " in page.content()), \
            "the filter did not move to the first A right B wrong sample"
        assert f"1 of {len(wanted)}" in page.content()
        assert f"A: p=<b>{first.a.p:.4f}</b>" in page.content()
        assert f"B: p=<b>{first.b.p:.4f}</b>" in page.content()
        for model, pred in (("a", first.a), ("b", first.b)):
            table = page.locator(f"table.tdu-rank-{model}")
            assert wait_for(lambda t=table: t.count() == 1)
            _, region, p_shown = table.locator("tr.tdu-cand").inner_text().split()
            assert region == f"r{pred.cand_idx}" and abs(float(p_shown) - pred.p) < 2e-4
            ranks = [float(v) for v in table.locator("td:nth-child(3)").all_inner_texts()]
            assert len(ranks) > 1 and ranks == sorted(ranks, reverse=True)
        page.get_by_role("button", name="Next (N)").click()
        if len(wanted) > 1:
            assert wait_for(lambda: f"<b>{wanted[1].id}</b> in " in page.content())
            assert re.search(r'class="tdu-pair-cell">A right B wrong<', page.content())
        browser.close()
