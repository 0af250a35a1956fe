"""What the screenshot scripts share: a free local port, headless Chromium on a viser page,
the tab's page object once its GUI is built, the shot with a word piece picked, and for the
dataset-mode shots a small generated test split and a model whose p spreads.

Imported as a sibling module by scripts/screenshot_*.py (run from the scripts folder or with
it on sys.path, as `python scripts/screenshot_viewer.py` does)."""

from __future__ import annotations

import argparse
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch
from playwright.sync_api import Page, sync_playwright

from core_model import InstructionTokenizer, TargetDependentUniter, make_config
from core_model.data.dataset import MLUFIDataset
from core_model.data.synth import generate
from core_model.model.checkpoint import save_checkpoint
from core_model.scoring.evaluate import predict

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def add_browser_args(parser: argparse.ArgumentParser, out: str) -> None:
    parser.add_argument("--out", default=out)
    parser.add_argument("--size", default="1600x1000",
                        help="browser window, WIDTHxHEIGHT (the docs' shots: 1600x1000)")
    parser.add_argument("--chromium", default="/usr/bin/chromium")


@contextmanager
def browser_page(url: str, args: argparse.Namespace) -> Iterator[Page]:
    """A headless Chromium page of --size on `url`, closed afterwards."""
    width, height = (int(v) for v in args.size.split("x"))
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=args.chromium, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": width, "height": height})
        page.goto(url)
        try:
            yield page
        finally:
            browser.close()


def first_tab(app):
    """The page object of the app's first tab (registered once its GUI is built)."""
    while not app.pages:
        time.sleep(0.05)
    return next(iter(app.pages.values()))


def wait_until(check, timeout: float = 5.0) -> None:
    """Poll `check` until it holds or `timeout` seconds pass (the shot is taken either way)."""
    end = time.monotonic() + timeout
    while not check() and time.monotonic() < end:
        time.sleep(0.05)


def last_long_word(pieces: list[str]) -> int:
    """A content word to pick: the last alphabetic piece of more than three letters."""
    words = [i for i, w in enumerate(pieces) if w.isalpha() and len(w) > 3]
    return words[-1] if words else 1


def shoot_with_word(page: Page, word: int, pieces: list[str], out: str | Path) -> None:
    """Pick word piece `word` in the attention panel (its boxes tint), then save the page."""
    page.get_by_label("Word", exact=True).click()
    page.get_by_role("option", name=f"{word}: {pieces[word]}", exact=True).click()
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()      # the "software WebGL rendering" notice covers the image
    time.sleep(3)          # let the image texture arrive and render
    page.screenshot(path=str(out))


def split_or_generated(data: str | None, work: Path) -> Path:
    """--data, or 6 generated tabletop images, all in the test split."""
    if data:
        return Path(data)
    generate("tabletop", work / "data", images=6, seed=1, fractions=(0.0, 0.0, 1.0),
             progress=False)
    return work / "data"


def spread_random_model(data: Path, out: Path) -> Path:
    """A demo-size model with random weights, its head rescaled so that p spreads around 0.5
    on the split (plain init gives p = 0.5 everywhere, and no failures to label)."""
    torch.manual_seed(0)
    model = TargetDependentUniter(make_config("demo")).eval()
    tokenizer = InstructionTokenizer()
    p = predict(model, MLUFIDataset(data, "test", model.config, tokenizer, size=None,
                                    progress=False))
    margin = np.log(p / (1 - p))
    scale = 2.0 / margin.std()
    with torch.no_grad():
        model.classifier.weight.mul_(scale)
        model.classifier.bias.mul_(scale)
        model.classifier.bias[1] -= float(margin.mean()) * scale
    return save_checkpoint(out, model, tokenizer)
