"""Memory stays bounded for any input: measured as peak RSS in a fresh subprocess."""

import json
import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest

from core_model.data.scene import MAX_REGIONS, Scene, SceneError, decode_image


def peak_rss_mb(code: str) -> dict:
    """Run `code` in a new interpreter; it prints a JSON dict. Adds 'start' and 'peak' (MB of
    the process's maximum resident set before and after the code)."""
    prog = ("import json, resource\n"
            "start = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024\n"
            + textwrap.dedent(code) +
            "\nout['start'] = start\n"
            "out['peak'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024\n"
            "print(json.dumps(out))\n")
    done = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def huge_tiff(side: int) -> bytes:
    """A small TIFF whose header says side x side: what a decompression bomb looks like."""
    ok, buf = cv2.imencode(".tiff", np.zeros((16, 16, 3), np.uint8))
    data = bytearray(buf.tobytes())
    order = "little" if data[:2] == b"II" else "big"
    ifd = int.from_bytes(data[4:8], order)
    for k in range(int.from_bytes(data[ifd:ifd + 2], order)):
        entry = ifd + 2 + 12 * k
        tag, kind = int.from_bytes(data[entry:entry + 2], order), \
            int.from_bytes(data[entry + 2:entry + 4], order)
        if tag in (256, 257):
            width = 2 if kind == 3 else 4
            data[entry + 8:entry + 8 + width] = side.to_bytes(width, order)
    return bytes(data)


def huge_webp(side: int) -> bytes:
    """An extended (VP8X) WebP header with a side x side canvas."""
    canvas = (side - 1).to_bytes(3, "little") * 2
    chunk = b"VP8X" + (10).to_bytes(4, "little") + b"\x00\x00\x00\x00" + canvas
    return b"RIFF" + (4 + len(chunk)).to_bytes(4, "little") + b"WEBP" + chunk


@pytest.mark.parametrize("make, side", [(huge_tiff, 20000), (huge_webp, 20000)])
def test_bombs_are_refused_before_decoding(make, side, tmp_path):
    path = tmp_path / "bomb.img"
    path.write_bytes(make(side))
    with pytest.raises(SceneError, match=f"{side} x {side} pixels"):
        decode_image(path.read_bytes(), name="bomb")
    out = peak_rss_mb(f"""
        from core_model.data.scene import SceneError, load_image
        try:
            load_image({str(path)!r})
            out = {{"refused": False}}
        except SceneError as exc:
            out = {{"refused": True, "why": str(exc)}}
    """)
    assert out["refused"], out
    assert out["peak"] - out["start"] < 300, out


def test_formats_off_the_allow_list_are_refused():
    for data in (b"GIF89a" + b"\x00" * 40, b"P6\n20000 20000\n255\n", b"\x00\x00\x01\x00"):
        with pytest.raises(SceneError, match="not a PNG, JPEG, BMP, WebP or TIFF"):
            decode_image(data)


def test_more_regions_than_the_limit_are_refused():
    boxes = [[0, 0, 10, 10]] * (MAX_REGIONS + 1)
    with pytest.raises(SceneError, match=f"at most {MAX_REGIONS} regions"):
        Scene(boxes=boxes, width=20, height=20)


@pytest.mark.slow
def test_the_largest_scene_scores_in_bounded_memory():
    """300 regions with the shipped model: one batch would hold several GB of activations."""
    out = peak_rss_mb("""
        import numpy as np, torch
        from core_model import Scene, Scorer
        from core_model.data.scene import MAX_REGIONS, load_image
        from viewer.regions import EXAMPLE_IMAGE
        torch.set_num_threads(1)
        scorer = Scorer.default()
        image = load_image(EXAMPLE_IMAGE)
        h, w = image.shape[:2]
        rng = np.random.default_rng(0)
        xy = rng.uniform(0, 0.8, (MAX_REGIONS, 2)) * [w, h]
        boxes = np.concatenate([xy, xy + rng.uniform(0.05, 0.2, (MAX_REGIONS, 2)) * [w, h]], 1)
        scene = Scene(boxes=boxes.clip(0, [w, h, w, h]), image=image)
        prepared = scorer.prepare(scene)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        result = scorer.score(prepared, "grab the red cup on the left", attention=[0])
        out = {"n": len(result.probs), "before_scoring": before,
               "maps": list(result.attention_of(0).shape)}
    """)
    assert out["n"] == 300 and out["maps"][-1] == out["maps"][-2]
    assert out["peak"] - out["before_scoring"] < 400, out   # the chunk budget is 256 MiB
