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
import tempfile
from pathlib import Path

import torch
from browser_shot import (
    add_browser_args,
    browser_page,
    first_tab,
    free_port,
    last_long_word,
    shoot_with_word,
    split_or_generated,
    spread_random_model,
    wait_until,
)

from core_model import Scorer
from core_model.model.paths import BUNDLED_DEMO, default_checkpoint
from recordings.labels import LabelStore
from viewer.dataset_mode import DatasetApp
from viewer.samples import DataSource


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="default: the shipped demo model, else random")
    parser.add_argument("--data", help="dataset folder; default: 6 generated tabletop images")
    add_browser_args(parser, "viewer-labelling.png")
    args = parser.parse_args()
    torch.set_num_threads(1)

    work = Path(tempfile.mkdtemp(prefix="tdu-labelling-"))
    data = split_or_generated(args.data, work)
    if args.checkpoint:
        checkpoint = Path(args.checkpoint)
    elif (BUNDLED_DEMO / "config.json").is_file():
        checkpoint = default_checkpoint()
    else:
        checkpoint = spread_random_model(data, work / "random-demo")
    print(f"model: {checkpoint}")
    source = DataSource.open(Scorer.from_checkpoint(checkpoint), checkpoint, data, "test",
                             size=None, progress=False)
    app = DatasetApp(source, failures=True, labels=LabelStore(work / "labels.sqlite"),
                     port=free_port())
    try:
        with browser_page(app.url, args) as page:
            page.get_by_role("button", name="Save label (Enter)").wait_for(timeout=60_000)
            tab = first_tab(app)
            page.keyboard.press("Enter")             # label the first failure as suggested
            page.locator(".tdu-saved").first.wait_for(timeout=15_000)   # "Saved AE for ..."
            for _ in range(len(tab.browser.order) - 1):
                shown = tab.view.prediction.id
                page.keyboard.press("n")
                wait_until(lambda shown=shown: tab.view.prediction.id != shown)
                if tab.labeller.suggestion.category != "OCE":
                    break
            pieces = tab.view.session.result.encoding.pieces
            shoot_with_word(page, last_long_word(pieces), pieces, args.out)
    finally:
        app.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
