"""Screenshot a recording in Rerun's web viewer (headless Chromium, everything on 127.0.0.1).

The viewer is Rerun's own (`rerun --serve-web`); the wasm viewer and the JPEG decode take a
while under software WebGL, hence the long wait.

    tdu record --checkpoint CKPT --data DIR --split test -o /tmp/failures.rrd
    python scripts/screenshot_recording.py /tmp/failures.rrd -o docs/recording.png
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path

from browser_shot import CHROMIUM_ARGS, free_port


def screenshot(rrd: Path, out: Path, wait: float, size: tuple[int, int], step: int) -> None:
    from playwright.sync_api import sync_playwright
    web, grpc = free_port(), free_port()
    log = tempfile.TemporaryFile()
    server = subprocess.Popen(["rerun", "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port",
                               str(web), "--port", str(grpc), str(rrd)],
                              stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        proxy = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            for _ in range(30):                      # the server takes a moment to listen
                if server.poll() is not None:
                    log.seek(0)
                    raise RuntimeError(f"rerun exited: {log.read().decode()[-500:]}")
                try:
                    page.goto(f"http://127.0.0.1:{web}/?url={proxy}",
                              wait_until="domcontentloaded", timeout=60_000)
                    break
                except Exception:  # playwright raises its own Error for a refused connection
                    time.sleep(1)
            else:
                raise RuntimeError(f"the web viewer on 127.0.0.1:{web} never answered")
            time.sleep(wait)
            page.mouse.click(size[0] // 8, 80)   # focus the viewer: blank space in the image view
            for _ in range(step):               # the right arrow steps time forward
                page.keyboard.press("ArrowRight")
                time.sleep(0.5)
            time.sleep(10 if step else 0)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out), timeout=300_000)
            browser.close()
    finally:   # the `rerun` script starts the viewer binary as its child: stop both
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
        log.close()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rrd", type=Path)
    p.add_argument("-o", "--out", type=Path, default=Path("docs/recording.png"))
    p.add_argument("--wait", type=float, default=60.0, help="seconds before the shot")
    p.add_argument("--size", default="1600x1000", help="viewport WIDTHxHEIGHT")
    p.add_argument("--step", type=int, default=0, help="which sample step to show")
    args = p.parse_args()
    if not args.rrd.is_file():
        print(f"no recording at {args.rrd}", file=sys.stderr)
        return 2
    width, height = (int(v) for v in args.size.split("x"))
    start = time.perf_counter()
    screenshot(args.rrd, args.out, args.wait, (width, height), args.step)
    print(f"wrote {args.out} in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
