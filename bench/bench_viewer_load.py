"""Several tabs typing at once into one `tdu-viewer`: instruction -> updated page, as a user sees
it, and the server's memory over time.

Starts the real command (bundled scene, shipped demo model) and headless Chromium with one
browser context per tab. Each tab types an instruction key by key (60 ms a key), then waits
until its page says that instruction was scored and ranked; the time from the last key to then
is one sample (the debounce included). Then it pauses 0.5-2 s and types the next. The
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


async def tab(browser, url: str, seed: int, until: float, latencies: list[float],
              viewport: tuple[int, int], loads: list[float]) -> None:
    context = await browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
    page = await context.new_page()
    opened = time.monotonic()
    await page.goto(url)
    await page.get_by_role("button", name=ROW).first.wait_for(timeout=120_000)
    loads.append(time.monotonic() - opened)
    box = page.locator(INPUT)
    scored = page.locator(".tdu-scored")
    rng = random.Random(seed)
    texts = instructions(400, seed=seed)
    for text in texts:
        if time.monotonic() > until:
            break
        await box.fill("")
        await box.press_sequentially(text, delay=60)
        typed = time.monotonic()
        while time.monotonic() - typed < 60:
            if await scored.count() and (await scored.first.inner_text()) == text:
                latencies.append(time.monotonic() - typed)
                break
            await asyncio.sleep(0.02)
        else:
            latencies.append(float("inf"))       # never shown: counted, not dropped
        await asyncio.sleep(rng.uniform(0.5, 2.0))
    await context.close()


async def run(url: str, tabs: int, seconds: float, pid: int, viewport: tuple[int, int]) -> dict:
    from playwright.async_api import async_playwright
    latencies: list[list[float]] = [[] for _ in range(tabs)]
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
                                                    viewport, loads) for k in range(tabs)))
        await browser.close()
    return {"latencies_s": latencies, "rss_mb": rss, "first_row_s": loads}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tabs", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=600)
    ap.add_argument("--out", type=Path, default=Path("out/viewer-load.json"))
    ap.add_argument("--viewport", default="1280x800", help="each tab's window, WxH")
    args = ap.parse_args()
    proc, url = start_viewer(free_port())
    try:
        viewport = tuple(int(v) for v in args.viewport.split("x"))
        result = asyncio.run(run(url, args.tabs, args.seconds, proc.pid, viewport))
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
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**summary, **result}, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
