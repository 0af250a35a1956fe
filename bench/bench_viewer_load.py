"""Several tabs typing at once into one `tdu-viewer`: instruction -> updated page, as a user sees
it, and the server's memory over time.

Starts the real command (bundled scene, shipped demo model) and headless Chromium with one
browser context per tab. Each tab types an instruction key by key (60 ms a key), then waits
until its page says that instruction was scored and ranked; the time from the last key to then
is one sample (the debounce included). Then it pauses 0.5-2 s and types the next (with
`--picture`, the last key after a 2 s pause, and the time to a changed picture as well). The
server's RSS is read from /proc every 5 s. Each tab's page load is timed too, from opening the
URL (the server has said it serves) to the first row of the candidate table.

    python bench/bench_viewer_load.py [--tabs 4] [--seconds 600] [--out out/load.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import random
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_viewer import instructions  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
INPUT = "xpath=//label[normalize-space()='Instruction']/ancestor::*[.//input][1]//input"
ROW = re.compile(r"^\d+\. region \d+ · p=")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def start_viewer(port: int) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "viewer.cli", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    for line in proc.stdout:
        if "tdu-viewer: serving" in line:
            return proc, line.split(" at ")[-1].strip()
    raise RuntimeError("tdu-viewer did not start")


async def first_row_after(page, url: str) -> float:
    """Seconds from opening `url` to the first row of its candidate table: the first-load
    figure of docs/benchmarks.md."""
    opened = time.monotonic()
    await page.goto(url)
    await page.get_by_role("button", name=ROW).first.wait_for(timeout=120_000)
    return time.monotonic() - opened


async def picture_changed(page, before: bytes, since: float, timeout: float = 10) -> float:
    """Seconds from `since` until the scene canvas looks different from `before`, polling
    screenshots: an upper bound, late by at most one screenshot."""
    canvas = page.locator("canvas").first
    while time.monotonic() - since < timeout:
        if await canvas.screenshot() != before:
            return time.monotonic() - since
    return float("inf")


async def tab(browser, url: str, seed: int, until: float, latencies: list[float],
              viewport: tuple[int, int], loads: list[float],
              pictures: list[float] | None = None) -> None:
    """`pictures`: also time the picture. Then the last key is typed after a pause, once the
    rest of the instruction is scored and drawn, so the picture before it can be kept."""
    context = await browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
    page = await context.new_page()
    loads.append(await first_row_after(page, url))
    box = page.locator(INPUT)
    scored = page.locator(".tdu-scored")
    rng = random.Random(seed)
    texts = instructions(400, seed=seed)
    for text in texts:
        if time.monotonic() > until:
            break
        await box.fill("")
        if pictures is None:
            await box.press_sequentially(text, delay=60)
        else:
            await box.press_sequentially(text[:-1], delay=60)
            await asyncio.sleep(2.0)
            before = await page.locator("canvas").first.screenshot()
            await box.press_sequentially(text[-1])
        typed = time.monotonic()
        while time.monotonic() - typed < 60:
            if await scored.count() and (await scored.first.inner_text()) == text:
                latencies.append(time.monotonic() - typed)
                break
            await asyncio.sleep(0.02)
        else:
            latencies.append(float("inf"))       # never shown: counted, not dropped
        if pictures is not None:
            pictures.append(await picture_changed(page, before, typed))
        await asyncio.sleep(rng.uniform(0.5, 2.0))
    await context.close()


async def run(url: str, tabs: int, seconds: float, pid: int, viewport: tuple[int, int],
              picture: bool = False) -> dict:
    from playwright.async_api import async_playwright
    latencies: list[list[float]] = [[] for _ in range(tabs)]
    pictures: list[list[float]] = [[] for _ in range(tabs)]
    loads: list[float] = []
    rss: list[tuple[float, float]] = []
    start = time.monotonic()
    until = start + seconds

    async def sample_memory() -> None:
        while time.monotonic() < until:
            rss.append((time.monotonic() - start, rss_mb(pid)))
            await asyncio.sleep(5)

    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        await asyncio.gather(sample_memory(), *(tab(browser, url, k, until, latencies[k],
                                                    viewport, loads,
                                                    pictures[k] if picture else None)
                                                for k in range(tabs)))
        await browser.close()
    return {"latencies_s": latencies, "rss_mb": rss, "first_row_s": loads,
            "picture_s": pictures if picture else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tabs", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=600)
    ap.add_argument("--out", type=Path, default=Path("out/viewer-load.json"))
    ap.add_argument("--viewport", default="1280x800", help="each tab's window, WxH")
    ap.add_argument("--picture", action="store_true",
                    help="also time instruction -> changed picture (the last key after a "
                         "pause, the picture polled by screenshots)")
    args = ap.parse_args()
    proc, url = start_viewer(free_port())
    try:
        viewport = tuple(int(v) for v in args.viewport.split("x"))
        result = asyncio.run(run(url, args.tabs, args.seconds, proc.pid, viewport,
                                 args.picture))
    finally:
        proc.terminate()
        proc.wait(timeout=60)
    every = np.concatenate([np.asarray(t) for t in result["latencies_s"]])
    rss = dict(result["rss_mb"])
    first_minute = max((v for t, v in rss.items() if t <= 60), default=float("nan"))
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text()
                .splitlines() if ln.startswith("model name")), platform.processor())
    summary = {
        "cpu": f"{cpu}, {os.cpu_count()} cores", "tabs": args.tabs, "seconds": args.seconds,
        "updates": int(every.size), "never_shown": int(np.isinf(every).sum()),
        "p50_s": float(np.percentile(every, 50)), "p95_s": float(np.percentile(every, 95)),
        "max_s": float(every.max()),
        "per_tab_p50_s": [float(np.median(t)) for t in result["latencies_s"]],
        "rss_after_1_min_mb": first_minute, "rss_at_end_mb": result["rss_mb"][-1][1],
        "first_row_s": result["first_row_s"],
    }
    if args.picture:
        shown = np.concatenate([np.asarray(t) for t in result["picture_s"]])
        summary.update(picture_p50_s=float(np.percentile(shown, 50)),
                       picture_p95_s=float(np.percentile(shown, 95)),
                       picture_never_changed=int(np.isinf(shown).sum()))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**summary, **result}, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
