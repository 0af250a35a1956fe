"""The examples/ scripts run as a user would run them, and the bundled scene is reproducible."""

import json
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from core_model import Scorer
from viewer.regions import EXAMPLE_IMAGE, EXAMPLE_REGIONS, generated_scene, scene_from_files

from .test_viewer import checkpoint  # noqa: F401  (the session-wide demo-sized checkpoint)

ROOT = Path(__file__).resolve().parents[1]


def test_score_scene_prints_the_scorers_ranking(checkpoint):  # noqa: F811
    out = subprocess.run([sys.executable, "examples/score_scene.py", "--checkpoint",
                          str(checkpoint), "--word", "red"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    scene, _ = scene_from_files(None, None)
    result = Scorer.from_checkpoint(checkpoint).score(
        scene, "grab the red bottle in the upper left box")
    best = result.best
    assert re.search(rf"^ 1\. region +{best}  p={result.probs[best]:.4f}", out.stdout, re.M), \
        out.stdout
    assert "attention of 'red' to each region" in out.stdout


def test_view_generated_scene_serves_the_page_and_stops(checkpoint, tmp_path):  # noqa: F811
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "examples/view_generated_scene.py", "--out",
                             str(tmp_path / "scene"), "--port", str(port), "--checkpoint",
                             str(checkpoint)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        url, lines = None, []
        deadline = time.monotonic() + 240
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            match = re.search(r"tdu-viewer: serving .* at (http://\S+)", line)
            url = match.group(1) if match else None
        assert url.startswith(f"http://127.0.0.1:{port}/?websocket="), "".join(lines)
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read().lower()
        regions = json.loads((tmp_path / "scene" / "regions.json").read_text())
        assert len(regions["boxes"]) >= 10 and regions["instructions"]
    finally:
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, "".join(lines) + rest


@pytest.mark.slow
def test_the_asset_script_makes_a_scene_the_viewer_opens(tmp_path):
    """viewer/assets is `python -m viewer.make_assets` output; the same call must keep working
    (pixels may change with the generator, which is why they are not compared)."""
    image, regions = generated_scene(tmp_path / "scene", seed=0)
    for img, reg in ((image, regions), (EXAMPLE_IMAGE, EXAMPLE_REGIONS)):
        scene, examples = scene_from_files(img, reg)
        assert len(scene) >= 10 and examples and scene.image is not None
