"""Open tdu-viewer's failure labelling page in headless Chromium and save a screenshot.

Makes docs/viewer-labelling.png: a generated tabletop test split, one failure labelled (Enter
on the suggestion), then the next failure with a specific suggestion, its target word's
attention picked in the side panel.

    python scripts/screenshot_labelling.py --out docs/viewer-labelling.png
    python scripts/screenshot_labelling.py --checkpoint RUN/best --data DIR --out shot.png

Without --checkpoint it uses the shipped demo model, or, while there is none, a random-weight
demo-size model whose head is rescaled so that p spreads (the picture then shows the page, not
a trained model's judgement).
"""

import argparse
import socket
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from playwright.sync_api import sync_playwright
from screenshot_viewer import CHROMIUM_ARGS, shoot_with_word  # a sibling script

from core_model import InstructionTokenizer, Scorer, TargetDependentUniter, make_config
from core_model.data.dataset import MLUFIDataset
from core_model.data.synth import generate
from core_model.model.checkpoint import save_checkpoint
from core_model.model.paths import BUNDLED_DEMO, default_checkpoint
from core_model.scoring.evaluate import predict
from recordings.labels import LabelStore
from viewer.dataset_mode import DatasetApp
from viewer.samples import DataSource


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="default: the shipped demo model, else random")
    parser.add_argument("--data", help="dataset folder; default: 6 generated tabletop images")
    parser.add_argument("--out", default="viewer-labelling.png")
    parser.add_argument("--size", default="1800x1000", help="browser window, WIDTHxHEIGHT")
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    args = parser.parse_args()
    torch.set_num_threads(1)

    work = Path(tempfile.mkdtemp(prefix="tdu-labelling-"))
    data = Path(args.data) if args.data else work / "data"
    if not args.data:
        generate("tabletop", data, images=6, seed=1, fractions=(0.0, 0.0, 1.0), progress=False)
    if args.checkpoint:
        checkpoint = Path(args.checkpoint)
    elif (BUNDLED_DEMO / "config.json").is_file():
        checkpoint = default_checkpoint()
    else:
        checkpoint = spread_random_model(data, work / "random-demo")
    print(f"model: {checkpoint}")
    source = DataSource.open(Scorer.from_checkpoint(checkpoint), checkpoint, data, "test",
                             size=None, progress=False)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = DatasetApp(source, failures=True, labels=LabelStore(work / "labels.sqlite"), port=port)
    width, height = (int(v) for v in args.size.split("x"))
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(app.url)
            page.get_by_role("button", name="Save label (Enter)").wait_for(timeout=60_000)
            while not app.pages:     # the page is registered once its GUI is built
                time.sleep(0.05)
            tab = next(iter(app.pages.values()))
            page.keyboard.press("Enter")             # label the first failure as suggested
            page.get_by_text("Saved").first.wait_for(timeout=15_000)
            for _ in range(len(tab.browser.order) - 1):
                shown = tab.view.prediction.id
                page.keyboard.press("n")
                for _ in range(100):
                    if tab.view.prediction.id != shown:
                        break
                    time.sleep(0.05)
                if tab.labeller.suggestion.category != "OCE":
                    break
            pieces = tab.view.session.result.encoding.pieces
            words = [i for i, w in enumerate(pieces) if w.isalpha() and len(w) > 3]
            word = words[-1] if words else 1
            shoot_with_word(page, word, pieces, args.out)
            browser.close()
    finally:
        app.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
