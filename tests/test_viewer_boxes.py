"""The boxes of the interactive page without a browser: tags that hide no other on the bundled
scene, per-object groups, the "nothing above the threshold" state, the sorted bars."""

import numpy as np
import pytest

from core_model import Scorer
from drawing.boxes import box_tags
from drawing.labels import overlaps
from viewer.regions import DEFAULT_EXAMPLES, scene_from_files
from viewer.state import Session, nothing_above, object_groups
from viewer.views import NO_WORD, bars_html

from .test_viewer import checkpoint, make_page, scorer, server, small_scene  # noqa: F401


@pytest.fixture(scope="module")
def bundled() -> Session:
    """The scene the viewer opens with no --image, scored by the shipped model for its first
    example instruction."""
    scene, examples = scene_from_files(None, None)
    session = Session(Scorer.default())
    session.load(scene, "example scene", examples)
    session.rescore(examples[0])
    return session


def tags_of(session: Session) -> dict[int, tuple[str, tuple[int, int, int, int]]]:
    """The tags Session.canvas draws, from the same inputs."""
    ld, opts, result = session.loaded, session.options, session.result
    return box_tags(ld.boxes, result.probs, ld.picture.shape, threshold=opts.threshold,
                    best=result.best, selected=session.selected)


@pytest.mark.parametrize("rank", [0, 3])
def test_no_tag_on_the_bundled_scene_hides_another(bundled, rank):
    result = bundled.result
    assert (result.probs >= 0.5).sum() >= 5         # the notebook's overlapping proposals
    bundled.pick(result.ranked()[rank])
    tags = tags_of(bundled)
    rects = [rect for _, rect in tags.values()]
    assert not any(overlaps(a, b) for i, a in enumerate(rects) for b in rects[i + 1:])
    assert result.best in tags and bundled.selected in tags
    assert tags[result.best][0].startswith("BEST ")
    bundled.pick(None)


def test_overlapping_proposals_group_greedily_down_the_ranking():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [0, 1, 10, 11], [50, 50, 60, 60],
                      [2, 2, 12, 12]], np.float64)
    groups = object_groups(boxes, [1, 3, 0, 4, 2])
    assert groups == {1: [1, 0, 4, 2], 3: [3]}   # members in rank order
    assert object_groups(boxes, [1, 3, 0, 4, 2], iou=0.99) == {k: [k] for k in [1, 3, 0, 4, 2]}
    with pytest.raises(ValueError, match="IoU threshold"):
        object_groups(boxes, [0, 1, 2, 3, 4], iou=0)
    with pytest.raises(ValueError, match="each of the 5 boxes once"):
        object_groups(boxes, [0, 1, 2, 3, 3])


def test_per_object_mode_draws_and_lists_one_box_per_group(bundled):
    bundled.options.per_object = True
    try:
        groups = bundled.groups()
        head = bundled.result.best
        assert len(groups[head]) > 1                   # the notebook's proposals are one object
        assert sum(len(m) for m in groups.values()) == len(bundled.loaded.scene)
        ld, result = bundled.loaded, bundled.result
        tags = box_tags(ld.boxes, result.probs, ld.picture.shape, threshold=0.5, best=head,
                        selected=head, grouped={k: len(m) - 1 for k, m in groups.items()})
        assert set(tags) <= set(groups)                # members of a group are not drawn
        assert tags[head][0].endswith(f" +{len(groups[head]) - 1}")
        member = groups[head][-1]                       # a click inside a member hits its head
        x1, y1, x2, y2 = ld.boxes[member]
        assert bundled.pick_at((x1 + x2) / 2, (y1 + y2) / 2) in groups
        bundled.pick(None)
    finally:
        bundled.options.per_object = False


def test_page_table_has_one_row_per_object_in_per_object_mode(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction("pick up the box")
    assert len(page.table.rows) == 4
    page.per_object.value = True                     # boxes 0 and 1 of small_scene: IoU 0.2
    page._options_changed()
    groups = page.session.groups()
    assert [r.label.split(" · ")[0].split("region ")[1] for r in page.table.rows] == \
        [str(k) for k in groups]
    page.session.options.per_object = False


def test_nothing_above_the_threshold_is_said_in_the_status_and_the_picture(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction("pick up the box")
    result = page.session.result
    best = result.best
    assert nothing_above(result, 0.0) is None
    page.threshold.value = min(1.0, float(result.probs[best]) + 0.01)
    page._options_changed()
    said = nothing_above(result, page.session.options.threshold)
    assert said.startswith("no box above p ") and f"the best is r{best} at " in said
    assert said in page.status.content
    plain = page.session.canvas()
    page.threshold.value = 0.0
    page._options_changed()
    assert not np.array_equal(plain, page.session.canvas())    # the banner is gone
    assert "no box above" not in page.status.content


def test_word_to_region_bars_are_sorted_and_cut_to_top_k():
    values = np.arange(15) / 15.0
    shown = bars_html([f"r{i}" for i in range(15)], values, "w2r", "t", top=10)
    assert shown.index("r14") < shown.index("r13") < shown.index("r5")
    assert "r4<" not in shown and "&hellip; 5 more" in shown
    assert "more" not in bars_html(["a", "b"], np.array([0.2, 0.1]), "w2r", "t", top=10)
    with pytest.raises(ValueError, match="2 labels for 3 values"):
        bars_html(["a", "b"], np.zeros(3), "w2r", "t")


def test_an_upload_resets_the_word_and_the_examples(server, scorer, tmp_path):  # noqa: F811
    import cv2
    page = make_page(server, scorer)
    page.set_instruction("pick up the box")
    page.attention.word.value = page.attention.word.options[2]     # picks a word: tints
    assert page.session.options.word == 1
    ok, png = cv2.imencode(".png", small_scene(1).image)
    assert page.load_upload("other.png", png.tobytes())
    assert page.attention.word.value == NO_WORD and page.session.options.word is None
    assert list(page.instruction.examples.options[1:]) == DEFAULT_EXAMPLES
