"""MLU-FI samples: IoU labelling, class balance, split sizes, splits by image."""

import numpy as np
import pytest

from core_model import make_config
from core_model.data.dataset import MLUFIDataset
from core_model.data.pfnpic import ImageRecord, ObjectRecord
from core_model.data.samples import image_samples, label_regions, subsample_pairs
from core_model.data.synth.grammar import BOX_POS

from .toydata import make_toy_dataset


def record(boxes, instructions=("grab it",)):
    objects = [ObjectRecord(box_xyxy=np.array(b, np.float32), dest_box="tl",
                            instructions=list(instructions), index=i) for i, b in enumerate(boxes)]
    return ImageRecord(image_path=None, image_file="7.png", width=200, height=200,
                       objects=objects, source="test")


def test_iou_rule_positive_above_0_7_negative_below_0_3_middle_dropped():
    gt = np.array([0, 0, 100, 100], np.float32)
    regions = np.array([[0, 0, 100, 90],     # IoU 0.90 -> positive
                        [0, 0, 100, 80],     # 0.80: also > 0.7 but not the best
                        [0, 0, 100, 50],     # 0.50 -> dropped
                        [0, 0, 100, 20],     # 0.20 -> negative
                        [150, 150, 190, 190]], np.float32)  # 0 -> negative
    positive, negatives, ious = label_regions(regions, gt)
    assert positive == 0
    assert negatives.tolist() == [3, 4]
    np.testing.assert_allclose(ious[:4], [0.9, 0.8, 0.5, 0.2], atol=1e-6)
    assert label_regions(regions[2:], gt)[0] is None


def test_each_instruction_gives_one_positive_and_one_negative():
    rec = record([[0, 0, 50, 50], [100, 100, 160, 160]], instructions=("a", "b", "c"))
    regions = np.array([[1, 1, 50, 50], [100, 100, 158, 160], [60, 0, 90, 40]], np.float32)
    samples = image_samples(rec, regions, seed=0)
    assert len(samples) == 2 * 2 * 3
    assert sum(s.label for s in samples) == len(samples) // 2
    for s in samples:
        assert (s.iou > 0.7) if s.label else (s.iou < 0.3)
    assert len({s.id for s in samples}) == len(samples)
    assert image_samples(rec, regions, seed=0) == samples
    # an object without a box above 0.7 gives nothing
    assert all(s.object_index == 0 for s in image_samples(rec, regions[[0, 2]], seed=0))


def test_hard_negatives_draw_the_other_object_of_the_same_kind_and_leave_the_rest():
    rec = record([[0, 0, 50, 50], [100, 100, 160, 160], [0, 120, 60, 190]],
                 instructions=("a", "b", "c", "d"))
    for obj, kind in zip(rec.objects, ("cup", "cup", "book"), strict=True):
        obj.extra["kind"] = kind
    regions = np.array([[1, 1, 50, 50], [100, 100, 158, 160], [0, 121, 60, 190],
                        [60, 0, 90, 40], [170, 0, 199, 30]], np.float32)
    uniform = image_samples(rec, regions, seed=3)
    hard = image_samples(rec, regions, seed=3, hard_negatives=1.0)
    assert image_samples(rec, regions, seed=3, hard_negatives=0.0) == uniform
    negatives = {s.pair: s.cand_idx for s in hard if s.label == 0}
    for s in hard:
        if s.label == 0 and s.object_index in (0, 1):     # a cup: the other cup's region
            assert s.cand_idx == 1 - s.object_index
    assert [s for s in hard if s.object_index == 2] == [s for s in uniform if s.object_index == 2]
    assert sum(s.label for s in hard) == len(hard) // 2 == len(negatives)
    # the uniform draw mostly picks background or the book for a cup: the option changes that
    assert any(s.cand_idx not in (0, 1) for s in uniform if s.label == 0 and s.object_index < 2)


def test_place_swaps_turn_the_target_into_a_negative_only_the_box_words_reject():
    rec = record([[0, 0, 50, 50], [100, 100, 160, 160]],
                 instructions=("Grab the red cup in the upper left box and put it in the lower "
                               "right bin.", "The red cup, please.", "the cup in the uper left box"))
    rec.objects[0].extra["instruction_info"] = [
        {"location": {"type": "place", "value": "tl"}}, {"location": None},
        {"location": {"type": "place", "value": "tl"}}]
    regions = np.array([[1, 1, 50, 50], [100, 100, 158, 160], [60, 0, 90, 40]], np.float32)
    plain = image_samples(rec, regions, seed=0)
    swapped = image_samples(rec, regions, seed=0, place_swaps=1.0)
    assert image_samples(rec, regions, seed=0, place_swaps=0.0) == plain
    changed = [s for s in swapped if s not in plain]
    assert len(changed) == 1                     # only the instruction whose box is found
    neg = changed[0]
    positive = next(s for s in swapped if s.pair == neg.pair and s.label == 1)
    assert neg.label == 0 and neg.cand_idx == positive.cand_idx and neg.info["place_swapped"]
    named = neg.info["location"]["value"]        # the info names the box the text now names
    assert named != "tl" and positive.info["location"]["value"] == "tl"
    assert any(phrase in neg.instruction for phrase in BOX_POS[named])
    assert "upper left" not in neg.instruction and neg.instruction.endswith(
        "box and put it in the lower right bin.")  # the destination is left alone
    assert neg.id != positive.id and len({s.id for s in swapped}) == len(swapped)
    assert sum(s.label for s in swapped) == len(swapped) // 2


def test_subsampling_keeps_whole_pairs_and_warns_when_short():
    rec = record([[0, 0, 50, 50], [100, 100, 160, 160]], instructions=("a", "b", "c"))
    regions = np.array([[1, 1, 50, 50], [100, 100, 158, 160], [60, 0, 90, 40]], np.float32)
    samples = image_samples(rec, regions)
    kept = subsample_pairs(samples, 6, seed=1, split="train")
    assert len(kept) == 6 and sum(s.label for s in kept) == 3
    with pytest.warns(UserWarning, match="only 12 available"):
        assert len(subsample_pairs(samples, 100, split="train")) == 12


def test_splits_share_no_image_and_are_balanced(tmp_path, tokenizer):
    root = make_toy_dataset(tmp_path / "toy", images=(6, 3, 3))
    cfg = make_config("demo", hidden_size=32, num_heads=2, intermediate_size=32,
                      feature_dim=16, crop_size=16, cnn_channels=[8])
    splits = {s: MLUFIDataset(root, s, cfg, tokenizer, size=None, progress=False)
              for s in ("train", "validation", "test")}
    images = {s: {x.image_file for x in d.samples} for s, d in splits.items()}
    assert not images["train"] & images["validation"]
    assert not images["train"] & images["test"] and not images["validation"] & images["test"]
    for d in splits.values():
        assert 2 * sum(s.label for s in d.samples) == len(d)
    batch = splits["train"].collate(list(range(10)))
    assert batch.regions.dtype.is_floating_point is False and batch.regions.shape[1:] == (3, 16, 16)
    assert batch.labels.tolist() == [s.label for s in splits["train"].samples[:10]]
    # the target region of each sequence is one of its context regions
    for b in range(10):
        assert batch.target_index[b] in batch.context_index[b][batch.context_mask[b]]


def test_split_sizes_default_to_the_papers(tmp_path, tokenizer):
    root = make_toy_dataset(tmp_path / "toy", images=(3, 1, 1))
    cfg = make_config("demo", hidden_size=32, num_heads=2, intermediate_size=32,
                      feature_dim=16, crop_size=16, cnn_channels=[8])
    with pytest.warns(UserWarning, match="train: 63330 samples asked for"):
        MLUFIDataset(root, "train", cfg, tokenizer, progress=False)
    assert len(MLUFIDataset(root, "train", cfg, tokenizer, size=8, progress=False)) == 8


def test_merged_folders_keep_every_image_and_sum_the_paper_sizes(tmp_path):
    import json

    from core_model.data.dataset import paper_size
    from core_model.data.merge import merge_datasets
    from core_model.data.pfnpic import load_split
    a = make_toy_dataset(tmp_path / "a", images=(3, 1, 1), seed=1)
    b = make_toy_dataset(tmp_path / "b", images=(2, 1, 2), seed=2)
    (b / "synth.json").write_text(json.dumps({"domain": "room"}))
    merged = merge_datasets([a, b], tmp_path / "ab")
    assert merged["images"] == {"train": 5, "validation": 2, "test": 3}
    train = load_split(tmp_path / "ab", "train")
    assert not train.problems
    assert {r.image_file for r in train.records} == {f"a-{i}.png" for i in range(3)} | {
        f"b-{i}.png" for i in range(2)}
    assert paper_size(tmp_path / "ab", "test") == 612 + 232
    with pytest.raises(FileExistsError, match="--overwrite"):
        merge_datasets([a, b], tmp_path / "ab")


def test_place_labels_name_the_instructions_place_and_the_candidates(tmp_path, tokenizer):
    root = make_toy_dataset(tmp_path / "toy", images=(3, 1, 1), places=True)
    config = make_config("demo", crop_size=16, cnn_channels=[8, 16], feature_dim=32)
    ds = MLUFIDataset(root, "train", config, tokenizer, size=None, place_swaps=1.0,
                      progress=False)
    places = ds.places()
    assert places == ["bl", "br", "tl", "tr"]
    named, own = ds.place_labels(places)
    for s, n, o in zip(ds.samples, named, own, strict=True):
        where = s.info.get("location")
        assert n == (places.index(where["value"]) if where else len(places))  # none named
        record = ds.records[s.image_file]
        if s.label:       # the target's own bin
            assert places[o] == record.objects[s.object_index].extra["attributes"]["place"]
    swapped = [i for i, s in enumerate(ds.samples) if s.info.get("place_swapped")]
    assert swapped      # the target, its bin named wrongly: named and own differ
    assert all(named[i] != own[i] and own[i] >= 0 for i in swapped)
    assert (own[[i for i, s in enumerate(ds.samples) if not s.label]] == -1).any()  # background


def test_an_instruction_naming_an_absent_object_makes_both_samples_negative():
    rec = record([[0, 0, 50, 50], [100, 100, 160, 160]], instructions=("grab the apple",))
    rec.objects[0].extra["instruction_info"] = [{"absent": True}]
    regions = np.array([[1, 1, 50, 50], [100, 100, 158, 160]], np.float32)
    samples = image_samples(rec, regions, seed=0)
    by_object = {o: [s.label for s in samples if s.object_index == o] for o in (0, 1)}
    assert by_object == {0: [0, 0], 1: [1, 0]}
