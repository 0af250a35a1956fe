"""Camera and lighting variants (core_model/data/camera.py) and the `camera` robustness set."""

import json

import cv2
import numpy as np
import pytest

from core_model.data.camera import CameraSettings, camera_variant
from core_model.data.perturb import perturb_split
from core_model.data.scene import load_image

from .conftest import split_lines

OFF = CameraSettings(exposure=(1, 1), gamma=(1, 1), white_balance=0, light_falloff=0,
                     viewpoint=0, blur=(0, 0), noise=(0, 0), jpeg_quality=(100, 100))


def squares(width=200, height=160):
    """Grey, with a red and a blue square: their boxes and the image."""
    image = np.full((height, width, 3), 128, np.uint8)
    boxes = np.array([[30, 40, 70, 80], [120, 60, 170, 120]], np.float64)
    for (x1, y1, x2, y2), colour in zip(boxes.astype(int), [(220, 30, 30), (30, 30, 220)],
                                        strict=True):
        image[y1:y2, x1:x2] = colour
    return image, boxes


def test_the_boxes_move_with_the_viewpoint():
    """Each square's pixels stay inside its moved box, which stays tight around them."""
    image, boxes = squares()
    for seed in range(5):
        warped, moved = camera_variant(image, boxes, np.random.default_rng(seed),
                                       CameraSettings(viewpoint=0.1, noise=(0, 0), blur=(0, 0),
                                                      light_falloff=0, exposure=(1, 1),
                                                      gamma=(1, 1), white_balance=0,
                                                      jpeg_quality=(95, 95)))
        assert warped.shape == image.shape and warped.dtype == np.uint8
        assert not np.allclose(moved, boxes, atol=1)
        for channel, (x1, y1, x2, y2) in zip((0, 2), moved, strict=True):
            other = 2 - channel
            ys, xs = np.nonzero((warped[..., channel].astype(int) - warped[..., other]) > 100)
            assert len(xs) > 500
            inside = (xs >= x1 - 1) & (xs <= x2 + 1) & (ys >= y1 - 1) & (ys <= y2 + 1)
            assert inside.mean() > 0.99
            covered = (xs.max() - xs.min()) * (ys.max() - ys.min()) / ((x2 - x1) * (y2 - y1))
            assert covered > 0.8


def test_switched_off_it_is_the_same_image_and_a_seed_gives_the_same_variant():
    image, boxes = squares()
    same, kept = camera_variant(image, boxes, np.random.default_rng(0), OFF)
    np.testing.assert_allclose(kept, boxes)
    assert np.abs(same.astype(int) - image).mean() < 1.5   # JPEG at quality 100 (chroma at edges)
    a, _ = camera_variant(image, boxes, np.random.default_rng(3))
    b, _ = camera_variant(image, boxes, np.random.default_rng(3))
    c, _ = camera_variant(image, boxes, np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.abs(a.astype(int) - image).mean() > 3      # the default settings change pixels


def test_bad_images_and_settings_are_refused():
    with pytest.raises(ValueError, match="uint8 image"):
        camera_variant(np.zeros((10, 10), np.uint8), np.zeros((0, 4)), np.random.default_rng(0))
    with pytest.raises(ValueError, match="blur: low 2 above high 1"):
        CameraSettings(blur=(2, 1))
    with pytest.raises(ValueError, match="JPEG quality"):
        CameraSettings(jpeg_quality=(0, 90))


def test_the_camera_set_redraws_every_image_and_moves_its_boxes(generated, tmp_path):
    out = tmp_path / "camera"
    counts = perturb_split(generated, out, "camera")
    assert counts["instructions_out"] == counts["instructions_in"] > 0
    assert not (out / "image_file").is_symlink()
    for a, b in zip(split_lines(generated), split_lines(out), strict=True):
        assert [o["instructions"] for o in a["objects"]] == [o["instructions"] for o in b["objects"]]
        assert all(i["perturbed"] == "camera" for o in b["objects"] for i in o["instruction_info"])
        old = load_image(generated / "image_file" / a["image_file"])
        new = load_image(out / "image_file" / b["image_file"])
        assert old.shape == new.shape and np.abs(old.astype(int) - new).mean() > 3
        moved = [o["bbox"] for o in b["objects"]]
        assert moved != [o["bbox"] for o in a["objects"]]
        assert all(0 <= m["x"] and m["x"] + m["width"] <= b["width"] + 1 for m in moved)
    again = tmp_path / "again"
    perturb_split(generated, again, "camera")
    first = sorted((out / "image_file").iterdir())[0]
    assert cv2.imread(str(first)).tobytes() == cv2.imread(str(again / "image_file" /
                                                              first.name)).tobytes()
    assert json.loads((out / "synth.json").read_text())["perturbed"]["kind"] == "camera"
