"""Open tdu-viewer's compare mode in headless Chromium and save a screenshot.

Makes docs/viewer-compare.png: checkpoint A against checkpoint B on a test split, filtered to
the samples A gets right and B wrong, both rankings side by side. Without checkpoints, A is the
shipped demo model and B a random-weight demo-size model whose p spreads around 0.5
(scripts/browser_shot.py makes it): a comparison with many disagreements, to show the
page, not a finding.

    python scripts/screenshot_compare.py --out docs/viewer-compare.png
    python scripts/screenshot_compare.py --checkpoint A/best --compare B/best --data DIR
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
from core_model.model.paths import default_checkpoint
from core_model.scoring.compare import A_ONLY, Comparison
from viewer.compare_mode import CompareApp
from viewer.samples import DataSource


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="model A; default: the shipped demo model")
    parser.add_argument("--compare", help="model B; default: a random-weight demo-size model")
    parser.add_argument("--data", help="dataset folder; default: 6 generated tabletop images")
    add_browser_args(parser, "viewer-compare.png")
    args = parser.parse_args()
    torch.set_num_threads(1)

    work = Path(tempfile.mkdtemp(prefix="tdu-compare-"))
    data = split_or_generated(args.data, work)
    a = Path(args.checkpoint) if args.checkpoint else default_checkpoint()
    b = Path(args.compare) if args.compare else spread_random_model(data, work / "random-demo")
    print(f"A: {a}\nB: {b}")
    sources = tuple(DataSource.open(Scorer.from_checkpoint(c), c, data, "test", size=None,
                                    progress=False) for c in (a, b))
    comparison = Comparison.of(sources[0].predictions, sources[1].predictions)
    app = CompareApp(sources, comparison, port=free_port())
    try:
        with browser_page(app.url, args) as page:
            page.get_by_role("button", name="Go to id").wait_for(timeout=60_000)
            tab = first_tab(app)
            if comparison.overall.counts[A_ONLY]:
                page.get_by_label("Show", exact=True).click()
                page.get_by_role("option", name=f"{A_ONLY}: ").click()
                wait_until(lambda: tab.pairs[tab.view.prediction.id].cell == A_ONLY)
            pieces = tab.view.session.result.encoding.pieces
            shoot_with_word(page, last_long_word(pieces), pieces, args.out)
    finally:
        app.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
