"""The PFN-PIC loader: the published layout, tdu's three-file layout, and every kind of bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from core_model.cli import main as tdu_main
from core_model.data.pfnpic import DatasetError, holdout_images, load_split, read_annotations

MINI = Path(__file__).parent / "fixtures" / "pfnpic_mini"


@pytest.fixture
def mini(tmp_path: Path) -> Path:
    """A writable copy of the fixture."""
    return Path(shutil.copytree(MINI, tmp_path / "pfnpic"))


def lines(path: Path) -> list[dict]:
    return [json.loads(t) for t in path.read_text().splitlines()]


def write_lines(path: Path, rows: list) -> None:
    path.write_text("".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in rows))


def test_published_layout_loads_without_problems():
    splits = {s: load_split(MINI, s, val_images=2) for s in ("train", "validation", "test")}
    assert all(not sp.problems for sp in splits.values())
    assert [len(splits[s].records) for s in ("train", "validation", "test")] == [4, 2, 2]
    names = [{r.image_file for r in sp.records} for sp in splits.values()]
    assert not (names[0] & names[1]) and not (names[0] & names[2]) and not (names[1] & names[2])
    # The official validation file is the test set when there is no en.test.jsonl.
    assert {r.image_file for r in splits["test"].records} == {"7.png", "8.png"}
    record = next(r for r in splits["train"].records if r.image_file == "1.png")
    first = lines(MINI / "en.train.jsonl")[0]["objects"][0]
    bb = first["bbox"]
    np.testing.assert_allclose(record.objects[0].box_xyxy,
                               [bb["x"], bb["y"], bb["x"] + bb["width"], bb["y"] + bb["height"]])
    assert record.objects[0].instructions == first["instructions"]
    assert record.objects[0].dest_box == first["dest_box"]
    assert (record.width, record.height) == (200, 160)          # read from the PNG header
    assert record.extra == {"pcd_file": "pcd_file/1.pcd"}
    assert record.gt_boxes.shape == (8, 4)
    assert splits["train"].num_instructions == 4 * 8 * 2


def test_image_file_may_carry_the_folder_prefix():
    records, problems = read_annotations(MINI / "en.train.jsonl", MINI / "image_file")
    assert not problems
    assert [r.image_file for r in records] == [f"{i}.png" for i in range(1, 7)]
    assert all(r.image_path == MINI / "image_file" / r.image_file for r in records)


def test_holdout_is_deterministic_and_sized():
    train = {r.image_file for r in load_split(MINI, "train", val_images=3, seed=5).records}
    val = {r.image_file for r in load_split(MINI, "validation", val_images=3, seed=5).records}
    assert len(val) == 3 and len(train) == 3 and not (train & val)
    assert val == {r.image_file for r in load_split(MINI, "validation", val_images=3,
                                                    seed=5).records}
    # Order of the file does not matter; other seeds draw other images.
    names = [f"{i}.png" for i in range(100)]
    assert holdout_images(names, 10, 1) == holdout_images(names[::-1], 10, 1)
    assert holdout_images(names, 10, 1) != holdout_images(names, 10, 2)
    assert load_split(MINI, "validation", val_images=0).records == []


def test_three_file_layout_is_used_as_is_and_extra_fields_kept(mini: Path):
    rows = lines(mini / "en.validation.jsonl")
    rows[0].update(width=200, height=160, domain="tabletop", descriptions=["a scene"])
    obj = rows[0]["objects"][0]
    obj.update(kind="can", attributes={"colour": "red"}, instruction_info=[
        {"kinds": ["colour"], "needs_context": False, "planted": None, "misspelled": False},
        {"kinds": ["colour"], "needs_context": True, "planted": "OOV", "misspelled": True}])
    write_lines(mini / "en.test.jsonl", rows[:1])
    write_lines(mini / "en.validation.jsonl", rows[1:])
    test = load_split(mini, "test")
    assert not test.problems and [r.image_file for r in test.records] == ["7.png"]
    assert test.records[0].extra["domain"] == "tabletop"
    assert test.records[0].objects[0].extra["instruction_info"][1]["planted"] == "OOV"
    assert test.records[0].objects[0].extra["kind"] == "can"
    assert len(load_split(mini, "train").records) == 6          # no hold-out in this layout
    assert [r.image_file for r in load_split(mini, "validation").records] == ["8.png"]


BAD_OBJECTS = [
    ({"dest_box": "tl", "instructions": ["x"]}, "bbox"),
    ({"bbox": {"x": 1, "y": 1, "width": "5", "height": 5}, "dest_box": "tl",
      "instructions": ["x"]}, "bbox.width"),
    ({"bbox": {"x": 1, "y": 1, "width": True, "height": 5}, "dest_box": "tl",
      "instructions": ["x"]}, "bbox.width"),
    ({"bbox": {"x": 1, "y": 1, "width": 0, "height": 5}, "dest_box": "tl",
      "instructions": ["x"]}, "no area"),
    ({"bbox": {"x": 190, "y": 10, "width": 30, "height": 5}, "dest_box": "tl",
      "instructions": ["x"]}, "outside the 200x160 image"),
    ({"bbox": {"x": -10, "y": 10, "width": 30, "height": 5}, "dest_box": "tl",
      "instructions": ["x"]}, "outside"),
    ({"bbox": {"x": 1, "y": 1, "width": 5, "height": 5}, "dest_box": "middle",
      "instructions": ["x"]}, "dest_box"),
    ({"bbox": {"x": 1, "y": 1, "width": 5, "height": 5}, "dest_box": "tl",
      "instructions": "pick it"}, "instructions"),
    ({"bbox": {"x": 1, "y": 1, "width": 5, "height": 5}, "dest_box": "tl",
      "instructions": ["ok", 3]}, "instructions"),
    ("not an object", "must be a JSON object"),
]


@pytest.mark.parametrize("bad, message", BAD_OBJECTS)
def test_a_bad_object_drops_only_that_object(mini: Path, bad, message: str):
    rows = lines(mini / "en.validation.jsonl")
    rows[1]["objects"].insert(3, bad)
    write_lines(mini / "en.validation.jsonl", rows)
    test = load_split(mini, "test")
    assert len(test.problems) == 1
    p = test.problems[0]
    assert (p.file, p.line, p.object_index) == ("en.validation.jsonl", 2, 3)
    assert message in p.message and "line 2, object 3" in str(p)
    assert [len(r.objects) for r in test.records] == [8, 8]
    assert [o.index for o in test.records[1].objects] == [0, 1, 2, 4, 5, 6, 7, 8]


def test_a_box_within_tolerance_is_clipped_not_dropped(mini: Path):
    rows = lines(mini / "en.validation.jsonl")
    rows[0]["objects"][0]["bbox"] = {"x": -1.5, "y": 150, "width": 30, "height": 11.5}
    write_lines(mini / "en.validation.jsonl", rows)
    test = load_split(mini, "test")
    assert not test.problems
    np.testing.assert_allclose(test.records[0].objects[0].box_xyxy, [0, 150, 28.5, 160])


BAD_LINES = [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "JSON object"),
    ({"objects": []}, "image_file"),
    ({"image_file": "../secret.png", "objects": []}, "inside image_file/"),
    ({"image_file": "/etc/passwd", "objects": []}, "inside image_file/"),
    ({"image_file": "7.png", "objects": {"a": 1}}, "\"objects\" must be a list"),
    ({"image_file": "missing.png", "objects": []}, "file not found"),
    ({"image_file": "broken.png", "objects": []}, "not a readable PNG, JPEG"),
    ({"image_file": "1.png", "width": 640, "height": 480, "objects": []}, "640x480"),
]


@pytest.mark.parametrize("bad, message", BAD_LINES)
def test_a_bad_line_drops_only_that_line(mini: Path, bad, message: str):
    (mini / "image_file" / "broken.png").write_bytes(b"this is not a picture")
    rows: list = lines(mini / "en.validation.jsonl")
    rows.insert(1, bad)
    write_lines(mini / "en.validation.jsonl", rows)
    test = load_split(mini, "test")
    assert [(p.file, p.line, p.object_index) for p in test.problems] == [
        ("en.validation.jsonl", 2, None)]
    assert message in test.problems[0].message
    assert [r.image_file for r in test.records] == ["7.png", "8.png"]
    assert [r.source for r in test.records] == ["en.validation.jsonl:1", "en.validation.jsonl:3"]


def test_a_repeated_image_is_reported_and_the_first_line_kept(mini: Path):
    rows = lines(mini / "en.validation.jsonl")
    write_lines(mini / "en.validation.jsonl", rows + [rows[0]])
    test = load_split(mini, "test")
    assert len(test.records) == 2 and test.records[0].source == "en.validation.jsonl:1"
    assert "already described on line 1" in test.problems[0].message


def test_decode_catches_a_truncated_image_with_an_intact_header(mini: Path):
    path = mini / "image_file" / "7.png"
    path.write_bytes(path.read_bytes()[:200])
    assert not load_split(mini, "test").problems              # the header alone looks fine
    problems = load_split(mini, "test", decode=True).problems
    assert len(problems) == 1 and "7.png" in problems[0].message


def test_problems_of_the_train_file_go_to_the_split_of_their_image(mini: Path):
    rows = lines(mini / "en.train.jsonl")
    held = set(holdout_images([r["image_file"].split("/")[-1] for r in rows], 2))
    bad = next(i for i, r in enumerate(rows) if r["image_file"].split("/")[-1] in held)
    rows[bad]["objects"][0]["dest_box"] = "nowhere"
    write_lines(mini / "en.train.jsonl", rows + ["{broken"])
    val, train = load_split(mini, "validation", val_images=2), load_split(mini, "train",
                                                                          val_images=2)
    assert [p.line for p in val.problems] == [bad + 1]
    assert [p.line for p in train.problems] == [len(rows) + 1]    # names no image: train


def test_folder_level_errors_are_raised(tmp_path: Path):
    with pytest.raises(DatasetError, match="does not exist"):
        load_split(tmp_path / "nowhere", "train")
    with pytest.raises(DatasetError, match="en.train.jsonl does not exist"):
        load_split(tmp_path, "train")
    with pytest.raises(DatasetError, match="unknown split"):
        load_split(MINI, "dev")


def test_data_check_command(mini: Path, capsys):
    assert tdu_main(["data", "check", str(MINI), "--val-images", "2"]) == 0
    out = capsys.readouterr().out
    assert "train" in out and "4 images" in out and "no problems" in out
    rows = lines(mini / "en.validation.jsonl")
    rows[0]["objects"][2]["bbox"]["width"] = -3
    write_lines(mini / "en.validation.jsonl", rows)
    assert tdu_main(["data", "check", str(mini)]) == 1
    out = capsys.readouterr().out
    assert "en.validation.jsonl line 1, object 2: bbox has no area" in out
    assert tdu_main(["data", "check", str(mini / "nowhere")]) == 2


def test_jpeg_size_is_found_past_large_metadata(mini: Path):
    _, jpg = cv2.imencode(".jpg", np.zeros((160, 200, 3), np.uint8))
    comment = b"\xff\xfe" + (60002).to_bytes(2, "big") + b"x" * 60000
    data = jpg.tobytes()
    (mini / "image_file" / "7.jpg").write_bytes(data[:2] + comment * 2 + data[2:])
    rows = lines(mini / "en.validation.jsonl")
    rows[0]["image_file"] = "7.jpg"
    write_lines(mini / "en.validation.jsonl", rows)
    test = load_split(mini, "test")
    assert not test.problems and (test.records[0].width, test.records[0].height) == (200, 160)
