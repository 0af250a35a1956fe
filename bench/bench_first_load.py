"""Where a new tab's first load goes: the viewer in this process, with time stamps around the
page build, and headless Chromium opening its URL in fresh contexts (no cache), each timed to
the first row of the candidate table.

    python bench/bench_first_load.py [--loads 3] [--patch-out-figures]

`--patch-out-figures` draws no attention figure at all, to measure what they cost the first
row. Stamps are seconds from opening the URL. The viewer's own code is whatever `viewer` this
interpreter imports first (put a worktree first on PYTHONPATH to time an older commit).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from bench_viewer_load import ARGS, CHROMIUM, ROW, free_port  # noqa: E402

from viewer import app as viewer_app  # noqa: E402
from viewer import views  # noqa: E402

STAMPS: list[tuple[str, float]] = []


def stamped(cls: type, name: str) -> None:
    """Wrap cls.name so each call leaves a stamp as it starts and as it ends."""
    method = getattr(cls, name)

    def wrapper(self, *args, **kwargs):
        STAMPS.append((f"{name} starts", time.monotonic()))
        out = method(self, *args, **kwargs)
        STAMPS.append((f"{name} ends", time.monotonic()))
        return out

    setattr(cls, name, wrapper)


async def loads(url: str, count: int) -> list[float]:
    from playwright.async_api import async_playwright
    out = []
    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        for k in range(count):
            context = await browser.new_context(viewport={"width": 1600, "height": 1000})
            page = await context.new_page()
            STAMPS.clear()
            page.on("websocket", lambda _: STAMPS.append(("WebSocket opens", time.monotonic())))
            opened = time.monotonic()
            await page.goto(url)
            html = time.monotonic()
            await page.get_by_role("button", name=ROW).first.wait_for(timeout=120_000)
            first_row = time.monotonic() - opened
            out.append(first_row)
            print(f"load {k}: HTML {html - opened:.2f} s, first row {first_row:.2f} s")
            for name, t in sorted(STAMPS, key=lambda s: s[1]):
                print(f"  {t - opened:6.2f}  {name}")
            await context.close()
        await browser.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--loads", type=int, default=3)
    p.add_argument("--patch-out-figures", action="store_true")
    args = p.parse_args()
    if args.patch_out_figures:
        views.LazyPlotly.figure = property(lambda self: views.EMPTY_FIGURE,
                                           lambda self, figure: None)
    for name in ("__init__", "set_instruction"):
        stamped(viewer_app.InteractivePage, name)
    from core_model import Scorer
    from viewer.regions import scene_from_files
    torch.set_num_threads(1)
    scene, examples = scene_from_files(None, None)          # the command's embedded default
    app = viewer_app.ViewerApp(Scorer.default(), viewer_app.StartScene(scene, "example scene",
                                                                       examples),
                               port=free_port())
    try:
        times = asyncio.run(loads(app.url, args.loads))
    finally:
        app.stop()
    print(f"first row: {', '.join(f'{t:.2f}' for t in times)} s; median "
          f"{sorted(times)[len(times) // 2]:.2f} s")

if __name__ == "__main__":
    main()
