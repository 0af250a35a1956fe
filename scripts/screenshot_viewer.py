"""Open tdu-viewer in headless Chromium, type an instruction, pick a word, save a screenshot.

Makes docs/viewer.png (the README's picture); also handy to see a scene without a desktop.

    python scripts/screenshot_viewer.py --out docs/viewer.png
    python scripts/screenshot_viewer.py --image photo.png --regions boxes.json --out shot.png
"""

import argparse
import socket
import time
from pathlib import Path

from playwright.sync_api import Page, sync_playwright

from core_model import Scorer
from viewer.app import StartScene, ViewerApp
from viewer.regions import scene_from_files

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]
INSTRUCTION_INPUT = "xpath=//label[normalize-space()='Instruction']/ancestor::*[.//input][1]//input"


def shoot_with_word(page: Page, word: int, pieces: list[str], out: str | Path) -> None:
    """Pick word piece `word` in the attention panel (its boxes tint), then save the page.
    scripts/screenshot_labelling.py ends the same way."""
    page.get_by_label("Word", exact=True).click()
    page.get_by_role("option", name=f"{word}: {pieces[word]}", exact=True).click()
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()      # the "software WebGL rendering" notice covers the image
    time.sleep(3)          # let the image texture arrive and render
    page.screenshot(path=str(out))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image", help="default: the bundled example scene")
    parser.add_argument("--regions",
                        help="regions JSON for --image (viewer/regions.py); default: proposed")
    parser.add_argument("--checkpoint", help="default: the shipped demo model")
    parser.add_argument("--instruction", help="default: the scene's first example instruction")
    parser.add_argument("--word", type=int, default=3,
                        help="word piece to pick (sequence position)")
    parser.add_argument("--out", default="viewer.png")
    parser.add_argument("--size", default="1800x1000", help="browser window, WIDTHxHEIGHT")
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    args = parser.parse_args()

    scorer = Scorer.from_checkpoint(args.checkpoint) if args.checkpoint else Scorer.default()
    scene, examples = scene_from_files(args.image, args.regions)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    name = Path(args.image).name if args.image else "example scene"
    app = ViewerApp(scorer, StartScene(scene, name, examples), port=port)
    width, height = (int(v) for v in args.size.split("x"))
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": width, "height": height})
            page.goto(app.url)
            page.get_by_text("Candidates (ranked)").wait_for(timeout=60_000)
            text = args.instruction or examples[0]
            page.locator(INSTRUCTION_INPUT).fill(text)
            while not app.pages:     # the page is registered once its GUI is built
                time.sleep(0.05)
            tab = next(iter(app.pages.values()))
            for _ in range(100):   # until the debounced rescore has run
                if tab.session.result is not None and tab.session.instruction == text:
                    break
                time.sleep(0.1)
            pieces = tab.session.result.encoding.pieces
            shoot_with_word(page, min(args.word, len(pieces) - 1), pieces, args.out)
            browser.close()
    finally:
        app.stop()
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
