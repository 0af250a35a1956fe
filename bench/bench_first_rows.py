"""First loads of several viewers side by side: each a `tdu-viewer` process (bundled scene,
shipped demo model) from a checkout of its own, opened in turn in fresh contexts of one headless
Chromium, each load timed from opening the URL to the first row of the candidate table.

    python bench/bench_first_rows.py --rounds 10 old=/tmp/worktree new=.:0.8 floor

NAME=DIR[:REST] runs the viewer of the checkout in DIR (a git worktree of an older commit, say)
with `REST_OF_PAGE_AFTER_S` set to REST when given; `floor` is a bare viser page whose only
content is one row button: what viser's own client costs before any page of ours. Loads go
round-robin over the variants, so a machine that slows down slows all of them alike; the first
round warms the browser and is not counted.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_viewer_load import ARGS, CHROMIUM, first_row_after, free_port  # noqa: E402

VIEWER = ("import sys, viewer.app as app, viewer.cli as cli\n"
          "if sys.argv[1] != '-': app.REST_OF_PAGE_AFTER_S = float(sys.argv[1])\n"
          "sys.exit(cli.main(['--port', sys.argv[2]]))")
FLOOR = ("import sys, time, viser\n"
         "server = viser.ViserServer(host='127.0.0.1', port=int(sys.argv[1]), verbose=False)\n"
         "server.on_client_connect(lambda c: c.gui.add_button('1. region 0 · p=0.5000'))\n"
         "print(f'tdu-viewer: serving at http://127.0.0.1:{sys.argv[1]}/', flush=True)\n"
         "while True: time.sleep(60)")


def start(spec: str) -> tuple[subprocess.Popen, str]:
    """The variant's server, once it says it serves: (process, URL)."""
    port = str(free_port())
    if spec == "floor":
        cmd, cwd = [sys.executable, "-c", FLOOR, port], None
    else:
        directory, _, rest = spec.partition(":")
        cwd = str(Path(directory).resolve())
        cmd = [sys.executable, "-c", VIEWER, rest or "-", port]
    env = dict(os.environ, PYTHONPATH=cwd or "", OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    for line in proc.stdout:
        if "tdu-viewer: serving" in line:
            return proc, line.split(" at ")[-1].strip()
    raise RuntimeError(f"{spec}: the server did not start")


async def loads(urls: dict[str, str], rounds: int) -> dict[str, list[float]]:
    from playwright.async_api import async_playwright
    out: dict[str, list[float]] = {name: [] for name in urls}
    async with async_playwright() as p:
        browser = await p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        for r in range(rounds + 1):
            for name, url in urls.items():
                context = await browser.new_context(viewport={"width": 1600, "height": 1000})
                page = await context.new_page()
                seconds = await first_row_after(page, url)
                if r:
                    out[name].append(seconds)
                await context.close()
        await browser.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("variants", nargs="+", help="NAME=DIR[:REST] or floor")
    args = ap.parse_args()
    specs = dict(v.split("=", 1) if "=" in v else (v, v) for v in args.variants)
    servers = {}
    try:
        for name, spec in specs.items():
            servers[name] = start(spec)
        times = asyncio.run(loads({n: url for n, (_, url) in servers.items()}, args.rounds))
    finally:
        for proc, _ in servers.values():
            proc.terminate()
    print("| variant | first row after opening the URL | median | max | within 2 s |")
    print("|---|---|---|---|---|")
    for name, t in times.items():
        print(f"| {name} | {', '.join(f'{x:.2f}' for x in t)} s | {statistics.median(t):.2f} s"
              f" | {max(t):.2f} s | {sum(x <= 2 for x in t)} of {len(t)} |")


if __name__ == "__main__":
    main()
