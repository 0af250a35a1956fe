"""Open tdu-viewer in headless Chromium, explain the best box by relevance, mask a word in
What if, and save a screenshot.

Makes docs/viewer-explain.png: the shipped demo model on the bundled scene, the attention
panel's bars and the box tint showing relevance, and the What if table with every candidate's
p before and after the word is masked.

    python scripts/screenshot_explain.py --out docs/viewer-explain.png
    python scripts/screenshot_explain.py --instruction "pick up the red can" --word red
"""

import argparse

import numpy as np
import torch
from browser_shot import add_browser_args, browser_page, first_tab, free_port, wait_until

from core_model import Scorer
from core_model.scoring.probes import occlude_words
from viewer.app import StartScene, ViewerApp
from viewer.regions import scene_from_files

INSTRUCTION_INPUT = "xpath=//label[normalize-space()='Instruction']/ancestor::*[.//input][1]//input"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="default: the shipped demo model")
    parser.add_argument("--instruction", help="default: the scene's first example instruction")
    parser.add_argument("--word", help="the word to mask; default: the one whose masking moves "
                                       "the best box's p most")
    add_browser_args(parser, "viewer-explain.png")
    parser.set_defaults(size="1600x1000")
    args = parser.parse_args()
    torch.set_num_threads(1)

    scorer = Scorer.from_checkpoint(args.checkpoint) if args.checkpoint else Scorer.default()
    scene, examples = scene_from_files(None, None)
    text = args.instruction or examples[0]
    words = [w.text for w in scorer.encode(text).words]
    moved = occlude_words(scorer, scene, text).top_delta
    word = args.word or words[int(np.argmax(np.abs(moved)))]
    if word not in words:
        parser.error(f"--word {word!r} is not a word of {text!r} ({', '.join(words)})")
    app = ViewerApp(scorer, StartScene(scene, "example scene", examples), port=free_port())
    try:
        with browser_page(app.url, args) as page:
            page.get_by_text("Candidates (ranked)").wait_for(timeout=60_000)
            tab = first_tab(app)
            page.locator(INSTRUCTION_INPUT).fill(text)
            wait_until(lambda: tab.session.result is not None and tab.session.instruction == text,
                       timeout=10)       # the debounced rescore
            for name, option in (("Explain by", "relevance"),
                                 ("Take out", f"{words.index(word)}: {word}")):
                page.get_by_label(name, exact=True).click()
                page.get_by_role("option", name=option, exact=True).click()
            page.locator("table.tdu-whatif").wait_for(timeout=30_000)
            for folder in ("Boxes", "Candidates (ranked)"):     # bring What if into view
                page.get_by_text(folder, exact=True).click()
            for close in page.locator(".mantine-Notification-closeButton").all():
                close.click()      # the "software WebGL rendering" notice covers the image
            wait_until(lambda: False, timeout=3)                # the image texture arrives
            page.screenshot(path=str(args.out))
    finally:
        app.stop()
    print(f"masked {word!r} in {text!r}\nwrote {args.out}")


if __name__ == "__main__":
    main()
