"""The split-reader seam: read_split finds a folder's format, and a registered format is used."""

from pathlib import Path

import pytest

from core_model.data import formats
from core_model.data.formats import detect_format, read_split, register_format
from core_model.data.pfnpic import DatasetError, ImageRecord, Split, load_split

MINI = Path(__file__).parent / "fixtures" / "pfnpic_mini"


def test_the_pfnpic_fixture_is_found_and_read_as_load_split_reads_it():
    assert detect_format(MINI) == "pfnpic"
    ours, theirs = read_split(MINI, "validation", val_images=2), load_split(MINI, "validation",
                                                                           val_images=2)
    assert [r.image_file for r in ours.records] == [r.image_file for r in theirs.records]
    assert ours.source == theirs.source


def test_a_folder_of_no_known_format_names_the_known_ones(tmp_path):
    (tmp_path / "annotations.csv").write_text("image,box\n")
    with pytest.raises(DatasetError, match=r"no known dataset format.*pfnpic \(en\.train/validation/test\.jsonl"):
        read_split(tmp_path, "train")
    with pytest.raises(DatasetError, match="does not exist"):
        read_split(tmp_path / "nowhere", "train")
    with pytest.raises(DatasetError, match="unknown dataset format 'coco'"):
        read_split(MINI, "train", format="coco")


def test_a_registered_format_is_detected_and_its_reader_used(tmp_path, monkeypatch):
    monkeypatch.setattr(formats, "FORMATS", dict(formats.FORMATS))
    (tmp_path / "toy.txt").write_text("one.png 40 30\n")
    calls = []

    def read_toy(root: Path, split: str, **options) -> Split:
        calls.append((root, split, options))
        name, w, h = (root / "toy.txt").read_text().split()
        record = ImageRecord(root / name, name, int(w), int(h), [], "toy.txt:1")
        return Split(split, [record], [], "toy.txt")

    register_format("toy", lambda root: (root / "toy.txt").is_file(), read_toy,
                    layout="toy.txt")
    split = read_split(tmp_path, "test", seed=3)
    assert calls == [(tmp_path, "test", {"seed": 3})]
    assert [(r.image_file, r.width) for r in split.records] == [("one.png", 40)]
    assert detect_format(MINI) == "pfnpic"          # the others are still found
    with pytest.raises(ValueError, match="taken"):
        register_format("toy", lambda root: False, read_toy, layout="")
