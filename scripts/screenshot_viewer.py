"""Open tdu-viewer in headless Chromium, type an instruction, pick a word, save a screenshot.

Makes docs/viewer.png (the README's picture) and docs/viewer-1280.png (a smaller window); also
handy to see a scene without a desktop.

    python scripts/screenshot_viewer.py --size 1600x1000 --out docs/viewer.png
    python scripts/screenshot_viewer.py --size 1280x720 --out docs/viewer-1280.png
    python scripts/screenshot_viewer.py --image photo.png --regions boxes.json --out shot.png
"""

import argparse
from pathlib import Path

from browser_shot import (
    add_browser_args,
    browser_page,
    first_tab,
    free_port,
    shoot_with_word,
    wait_until,
)

from core_model import Scorer
from viewer.app import StartScene, ViewerApp
from viewer.regions import scene_from_files

INSTRUCTION_INPUT = "xpath=//label[normalize-space()='Instruction']/ancestor::*[.//input][1]//input"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image", help="default: the bundled example scene")
    parser.add_argument("--regions",
                        help="regions JSON for --image (viewer/regions.py); default: proposed")
    parser.add_argument("--checkpoint", help="default: the shipped demo model")
    parser.add_argument("--instruction", help="default: the scene's first example instruction")
    parser.add_argument("--word", type=int, default=3,
                        help="word piece to pick (sequence position)")
    add_browser_args(parser, "viewer.png")
    args = parser.parse_args()

    scorer = Scorer.from_checkpoint(args.checkpoint) if args.checkpoint else Scorer.default()
    scene, examples = scene_from_files(args.image, args.regions)
    name = Path(args.image).name if args.image else "example scene"
    app = ViewerApp(scorer, StartScene(scene, name, examples), port=free_port())
    try:
        with browser_page(app.url, args) as page:
            page.get_by_text("Candidates (ranked)").wait_for(timeout=60_000)
            text = args.instruction or examples[0]
            page.locator(INSTRUCTION_INPUT).fill(text)
            tab = first_tab(app)
            wait_until(lambda: tab.session.result is not None and tab.session.instruction == text,
                       timeout=10)       # the debounced rescore
            pieces = tab.session.result.encoding.pieces
            shoot_with_word(page, min(args.word, len(pieces) - 1), pieces, args.out)
    finally:
        app.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
