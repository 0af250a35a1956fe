"""The synthetic benchmark generator: determinism, format, and that its labels are true."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from core_model.cli import main
from core_model.data.synth import KINDS, SynthError, generate
from core_model.data.synth.compose import Stage
from core_model.data.synth.dataset import split_counts
from core_model.data.synth.semantics import Meaning, resolve
from core_model.data.synth.sprites import Sprite
from core_model.data.synth.world import IVI_MAX_AREA, IVI_MIN_SIDE, SceneObject, SynthScene
from core_model.model.tokenizer import InstructionTokenizer

SPLITS = ("train", "validation", "test")
INSTRUCTION_KINDS = {"attribute", "location", "relation", "destination", "casual"}


def read(out: Path) -> list[dict]:
    return [json.loads(line) for s in SPLITS
            for line in (out / f"en.{s}.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict[str, tuple[Path, list[dict]]]:
    out = {}
    for domain, n in (("tabletop", 8), ("room", 12)):
        path = tmp_path_factory.mktemp(domain)
        generate(domain, path, n, seed=11, progress=False)
        out[domain] = (path, read(path))
    return out


def all_records(data) -> list[dict]:
    return [r for _, records in data.values() for r in records]


def instructions(data):
    for r in all_records(data):
        for i, obj in enumerate(r["objects"]):
            for text, info in zip(obj["instructions"], obj["instruction_info"], strict=True):
                yield r, i, text, info


def scene_of(record: dict) -> SynthScene:
    """The scene as the generator's semantics see it, rebuilt from the jsonl record only."""
    objects = []
    for o in record["objects"]:
        b, a = o["bbox"], o["attributes"]
        obj = SceneObject(o["kind"], a["colour"], a["pattern"], a["size"], a["place"],
                          o["dest_box"], (b["x"], b["y"], b["x"] + b["width"],
                                          b["y"] + b["height"]))
        objects.append(obj)
    near = (0.035 if record["domain"] == "tabletop" else 0.04) * record["width"]
    image = np.zeros((record["height"], record["width"], 3), np.uint8)
    return SynthScene(record["domain"], image, objects, (), near=near)


@pytest.mark.slow          # two spawned worker processes each load the tokenizer
def test_same_seed_gives_the_same_bytes_with_any_number_of_workers(tmp_path):
    generate("tabletop", tmp_path / "a", 3, seed=5, progress=False)
    generate("tabletop", tmp_path / "b", 3, seed=5, workers=2, progress=False)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*")
                   if p.is_file())
    assert len(files) == 3 + 4
    for f in files:
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes(), f


def test_different_seeds_differ(tmp_path):
    generate("room", tmp_path / "a", 2, seed=1, progress=False)
    generate("room", tmp_path / "b", 2, seed=2, progress=False)
    for name in ("000000.png", "000001.png"):
        assert ((tmp_path / "a" / "image_file" / name).read_bytes()
                != (tmp_path / "b" / "image_file" / name).read_bytes())
    assert read(tmp_path / "a") != read(tmp_path / "b")


def test_splits_are_by_image_and_cover_every_image(data):
    path, _ = data["tabletop"]
    names = {s: [json.loads(x)["image_file"] for x in
                 (path / f"en.{s}.jsonl").read_text().splitlines()] for s in SPLITS}
    seen = [n for s in SPLITS for n in names[s]]
    assert len(seen) == len(set(seen)) == 8
    assert set(seen) == {p.name for p in (path / "image_file").glob("*.png")}
    assert [len(names[s]) for s in SPLITS] == split_counts(8, (0.86, 0.07, 0.07)) == [6, 1, 1]
    meta = json.loads((path / "synth.json").read_text())
    assert meta["domain"] == "tabletop" and meta["seed"] == 11 and meta["version"]
    assert meta["splits"] == {"train": 6, "validation": 1, "test": 1}
    assert meta["kinds"] == list(KINDS)


def test_split_counts():
    assert split_counts(100, (0.86, 0.07, 0.07)) == [86, 7, 7]
    assert split_counts(5, (0.86, 0.07, 0.07)) == [3, 1, 1]
    assert split_counts(4, (1.0, 0.0, 0.0)) == [4, 0, 0]
    assert sum(split_counts(7, (0.5, 0.25, 0.25))) == 7


def test_images_match_their_records(data):
    for domain, (path, records) in data.items():
        for r in records:
            img = cv2.imread(str(path / "image_file" / r["image_file"]))
            assert img.shape == (r["height"], r["width"], 3)
            assert img.std() > 20                       # a picture, not a flat fill
            assert r["domain"] == domain and r["pcd_file"] is None
            assert 2 <= len(r["descriptions"]) <= 3 and all(d.endswith(".") for d in
                                                            r["descriptions"])


def test_objects_boxes_and_kinds(data):
    for domain, (_, records) in data.items():
        counts = [len(r["objects"]) for r in records]
        if domain == "tabletop":
            assert min(counts) >= 12 and np.mean(counts) >= 15
        else:
            assert min(counts) >= 2 and 4 <= np.mean(counts) <= 8
        for r in records:
            places = {o["attributes"]["place"] for o in r["objects"]}
            for o in r["objects"]:
                b = o["bbox"]
                assert all(isinstance(b[k], int) for k in ("x", "y", "width", "height"))
                assert b["x"] >= 0 and b["y"] >= 0 and b["width"] > 0 and b["height"] > 0
                assert b["x"] + b["width"] <= r["width"] and b["y"] + b["height"] <= r["height"]
                assert o["kind"] in KINDS
                assert o["dest_box"] != o["attributes"]["place"]
                if domain == "tabletop":
                    assert o["dest_box"] in ("tl", "tr", "bl", "br")
                    assert places <= {"tl", "tr", "bl", "br"}
                else:
                    assert o["dest_box"].split("/")[0] in ("shelf", "table", "sink", "cabinet")


def test_every_object_has_three_instructions_with_their_kinds(data):
    for r, i, text, info in instructions(data):
        obj = r["objects"][i]
        assert len(obj["instructions"]) >= 3
        assert len(set(obj["instructions"])) == len(obj["instructions"])
        assert text.strip() and set(info["kinds"]) <= INSTRUCTION_KINDS
        assert "attribute" in info["kinds"] and info["mentions"]
        assert ("location" in info["kinds"]) == (info["location"] is not None)
        assert ("relation" in info["kinds"]) == (info["relation"] is not None)
        assert ("destination" in info["kinds"]) == (info["destination"] is not None)
        if info["destination"] is not None:
            assert info["destination"] == obj["dest_box"]
        attrs = {"kind": obj["kind"], **obj["attributes"]}
        assert all(attrs[k] == v for k, v in info["mentions"].items())
    kinds = {k for _, _, _, info in instructions(data) for k in info["kinds"]}
    assert kinds == INSTRUCTION_KINDS


def test_needs_context_is_true_exactly_when_attributes_fit_several_objects(data):
    flags = []
    for r, _, _, info in instructions(data):
        fits = [o for o in r["objects"]
                if all(({"kind": o["kind"], **o["attributes"]})[k] == v
                       for k, v in info["mentions"].items())]
        assert info["needs_context"] == (len(fits) > 1)
        flags.append(info["needs_context"])
    assert np.mean(flags) >= 0.3


def test_instructions_pick_out_their_target_unless_planted_ambiguous(data):
    ambiguous = 0
    for r, i, text, info in instructions(data):
        scene = scene_of(r)
        loc = info["location"] and (info["location"]["type"], info["location"]["value"])
        rel = info["relation"] and (info["relation"]["type"],
                                    tuple(info["relation"]["anchors"]))
        found = resolve(scene, Meaning.of(info["mentions"], loc, rel))
        if info["planted"] == "AE":
            ambiguous += 1
            assert i in found and len(found) > 1, text
        else:
            assert found == [i], text
        if rel:                       # anchors are named by attributes that fit them alone
            for a, m in zip(rel[1], info["relation"]["anchor_mentions"], strict=True):
                fits = [j for j, o in enumerate(scene.objects)
                        if all(getattr(o, k) == v for k, v in m.items())]
                assert fits == [a]
    assert ambiguous > 0


def test_planted_causes_are_true_and_a_minority(data):
    tok = InstructionTokenizer()
    planted = []
    for r, i, text, info in instructions(data):
        b = r["objects"][i]["bbox"]
        small = min(b["width"], b["height"]) <= IVI_MIN_SIDE or \
            b["width"] * b["height"] <= IVI_MAX_AREA
        assert (info["planted"] == "IVI") == small or info["planted"] == "AE", text
        split = [w.text for w in tok.tokenize(text).oov_words]
        if info["planted"] == "OOV":
            assert split, text
        elif info["planted"] is None:
            assert not split, (text, split)   # the grammar's own words are all in vocabulary
        if info["misspelled"]:
            assert info["planted"] in ("OOV", "ER", "IVI")
        planted.append(info["planted"])
    causes = {p for p in planted if p}
    assert causes == {"OOV", "AE", "ER", "IVI"}
    share = np.mean([p is not None for p in planted])
    assert 0.05 <= share <= 0.2


def test_er_objects_hold_parts_of_others(data):
    for r in all_records(data):
        boxes = [o["bbox"] for o in r["objects"]]
        for i, o in enumerate(r["objects"]):
            if o["instruction_info"][0]["planted"] != "ER":
                continue
            b = boxes[i]
            overlaps = [j for j, c in enumerate(boxes) if j != i
                        and min(b["x"] + b["width"], c["x"] + c["width"]) > max(b["x"], c["x"])
                        and min(b["y"] + b["height"], c["y"] + c["height"]) > max(b["y"],
                                                                                   c["y"])]
            assert overlaps


def test_visible_boxes_are_tight_and_shrink_under_occlusion():
    stage = Stage(np.zeros((60, 80, 3), np.float32))
    alpha = np.zeros((10, 20), np.float32)
    alpha[2:8, 3:17] = 1.0
    sprite = Sprite(np.full((10, 20, 3), 200, np.float32), alpha, 0.0)
    p = stage.place(sprite, 30.0, 20.0)
    stage.draw(p, 0)
    box, pixels = stage.visible_boxes(1, [p.bounds()])[0]
    assert box == (23, 17, 37, 23) and pixels == 14 * 6
    cover = np.zeros((10, 10), np.float32)
    cover[:, :] = 1.0
    q = stage.place(Sprite(np.zeros((10, 10, 3), np.float32), cover, 0.0), 38.0, 20.0)
    stage.draw(q, 1)
    (box0, _), _ = stage.visible_boxes(2, [p.bounds(), q.bounds()])
    assert box0 == (23, 17, 33, 23)


@pytest.mark.parametrize("kwargs, message", [
    ({"domain": "kitchen"}, "unknown domain"),
    ({"images": 0}, "positive"),
    ({"seed": -1}, ">= 0"),
    ({"fractions": "0.8,0.1"}, "three"),
    ({"fractions": "0.8,0.1,0.3"}, "add up to 1"),
    ({"fractions": "a,b,c"}, "three numbers"),
])
def test_bad_arguments_are_refused(tmp_path, kwargs, message):
    args = {"domain": "tabletop", "out": tmp_path / "out", "images": 2, "seed": 0,
            "progress": False, **kwargs}
    with pytest.raises(SynthError, match=message):
        generate(**args)
    assert not (tmp_path / "out").exists()


def test_existing_folders_are_not_overwritten_by_accident(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(SynthError, match="not empty"):
        generate("room", mine, 1, 0, progress=False)
    with pytest.raises(SynthError, match="not a `tdu synth` output"):
        generate("room", mine, 1, 0, overwrite=True, progress=False)
    assert (mine / "notes.txt").read_text() == "keep me" and len(list(mine.iterdir())) == 1
    out = tmp_path / "synth"
    generate("room", out, 3, 0, progress=False)
    (out / "regions.json").write_text("{}")          # someone else's file next to ours
    generate("room", out, 1, 0, overwrite=True, progress=False)
    assert len(list((out / "image_file").iterdir())) == 1 and len(read(out)) == 1
    assert (out / "regions.json").read_text() == "{}"
    (out / "synth.json").unlink()                    # as if a run had been interrupted
    with pytest.raises(SynthError, match="regions.json"):
        generate("room", out, 2, 0, overwrite=True, progress=False)
    (out / "regions.json").unlink()
    generate("room", out, 2, 0, overwrite=True, progress=False)
    assert len(read(out)) == 2


def test_cli(tmp_path, capsys):
    assert main(["synth", "--domain", "room", "--out", str(tmp_path / "o"), "--images", "2",
                 "--seed", "3", "--quiet"]) == 0
    assert "wrote 2 room images" in capsys.readouterr().out
    assert len(read(tmp_path / "o")) == 2
    assert main(["synth", "--domain", "room", "--out", str(tmp_path / "o"), "--images", "2",
                 "--quiet"]) == 2
    assert "not empty" in capsys.readouterr().err
