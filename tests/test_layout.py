"""SequenceLayout: the spans of [text; target; context], its labels, and a padded batch's."""

import pytest
import torch

from core_model import Scorer
from core_model.model.batching import scene_batch
from core_model.model.layout import SequenceLayout

from .conftest import random_scene
from .test_model import make_batch


def test_spans_cover_the_sequence_in_order():
    layout = SequenceLayout(text_len=5, num_regions=3)
    positions = list(range(layout.length))
    assert layout.length == 9
    assert positions[layout.text] == [0, 1, 2, 3, 4]
    assert layout.target == 5
    assert positions[layout.context] == [6, 7, 8]
    assert positions[layout.image] == [5, 6, 7, 8]
    assert [layout.region(k) for k in range(3)] == positions[layout.context]
    with pytest.raises(IndexError):
        layout.region(3)


def test_labels_name_every_position():
    layout = SequenceLayout(text_len=4, num_regions=2)
    assert layout.labels(["[CLS]", "red", "can", "[SEP]"]) == [
        "[CLS]", "red", "can", "[SEP]", "[TARGET]", "region 0", "region 1"]
    assert layout.labels(["[CLS]", "can", "[SEP]"])[:5] == [
        "[CLS]", "can", "[SEP]", "[PAD]", "[TARGET]"]
    with pytest.raises(ValueError, match="do not fit"):
        layout.labels(["a"] * 5)


def test_a_padded_batch_has_one_layout_at_batch_offsets(tiny_model):
    """Texts of 7, 4, 9 pieces and 5, 3, 6 regions: every sequence puts its target at the
    padded text length and its context after it; the masks say which slots are real."""
    batch = make_batch(tiny_model, extra_text=2, extra_regions=1)
    layout = batch.layout
    assert (layout.text_len, layout.num_regions) == (9 + 2, 6 + 1)
    x, key_mask = tiny_model.embed(batch)
    assert x.shape[1] == layout.length
    assert torch.equal(key_mask[:, layout.text], batch.text_mask)
    assert key_mask[:, layout.target].all()
    assert torch.equal(key_mask[:, layout.context], batch.context_mask)
    assert layout.labels(["[CLS]", "a", "b", "[SEP]"])[4:layout.target] == ["[PAD]"] * 7
    out = tiny_model(batch, output_hidden=True)
    torch.testing.assert_close(tiny_model.head(out.hidden, layout), out.logits)


def test_the_scorer_carries_its_batches_layout(tiny_model, tokenizer):
    scene = random_scene(4, tiny_model.config.feature_dim)
    scorer = Scorer(tiny_model, tokenizer)
    result = scorer.score(scene, "grab the red cup")
    prepared = scorer.prepare(scene)
    batch = scene_batch(result.encoding.ids, prepared.regions, prepared.region_loc, range(4),
                        regions_encoded=True)
    assert batch.layout == result.layout == SequenceLayout(len(result.encoding), 4)
    assert result.labels == result.layout.labels(result.encoding.pieces)
