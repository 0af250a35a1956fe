"""Dataset mode's filters by top-1 outcome, suggested category, label and p range, the margin
and confidence orders, the SceneIndex they read, and the thumbnail grid, without a browser."""

import threading
from dataclasses import dataclass

import numpy as np
import pytest

from core_model.scoring.predictions import top1
from drawing.palette import BLUE, GREEN
from drawing.tiles import crop_box, sample_tile
from recordings.labels import LabelStore
from viewer.browse import ANY, INDEX_SORTS, SORTS, BrowseError, Browser
from viewer.dataset_mode import DatasetPage
from viewer.grid import GridLayout, ImageCache, grid_canvas
from viewer.labelling import Labeller
from viewer.scene_index import Facts, SceneIndex, margin

from .test_predictions import prediction
from .test_viewer_dataset import one_thread, run, server, source  # noqa: F401  (fixtures)

PREDS = [prediction("TP", id="a0", p=0.90), prediction("FN", id="a1", p=0.20),
         prediction("TN", id="a2", p=0.10), prediction("FP", id="a3", p=0.70),
         prediction("FN", id="a4", p=0.45), prediction("FP", id="a5", p=0.95)]
FACTS = [Facts(0.90, True, 0.30, None), Facts(0.20, False, -0.50, "AE"),
         Facts(0.10, False, -0.05, None), Facts(0.70, False, 0.10, "ER"),
         Facts(0.45, True, -0.20, "AE"), Facts(0.95, False, 0.02, "OOV")]


@dataclass
class FakeIndex:
    """A SceneIndex's surface, filled by hand."""

    facts: list
    done: int = 6
    total: int = 6

    @property
    def complete(self) -> bool:
        return self.done == self.total

    @property
    def progress(self) -> str:
        return f"top-1 for {self.done} of {self.total} scenes"


def ids(b: Browser) -> list[str]:
    return [b.predictions[i].id for i in b.order]


def test_top1_suggestion_label_and_p_filters_combine_and_keep_the_shown_sample():
    saved = {"a1": "AE", "a3": "ER"}
    b = Browser(PREDS, index=FakeIndex(FACTS), label_of=lambda r: saved.get(r.id))
    b.step(3)                                           # a3
    b.set_top1("wrong")
    assert ids(b) == ["a1", "a2", "a3", "a5"] and b.current.id == "a3"
    b.set_cell("failures")
    assert ids(b) == ["a1", "a3", "a5"] and b.current.id == "a3"
    b.set_p_range(0.5, 1.0)
    assert ids(b) == ["a3", "a5"]
    b.set_category("OOV")                               # a3 is an ER: back to the first
    assert ids(b) == ["a5"] and b.current.id == "a5"
    assert b.filters == "failures, top-1 wrong, suggested OOV, p 0.50-1.00"
    b.set_category(ANY)
    b.set_p_range(0.0, 1.0)
    b.set_label("unlabelled")
    assert ids(b) == ["a5"]
    b.set_top1(ANY)
    assert ids(b) == ["a4", "a5"]
    b.set_label("AE")
    assert ids(b) == ["a1"]
    b.set_label(ANY)
    saved["a5"] = "OCE"                                 # another tab saves: read when set
    b.set_label("unlabelled")
    assert ids(b) == ["a4"]
    b.labelled("a4", "IVI")                             # this tab saves: the next change sees it
    b.set_cell("all")
    assert ids(b) == ["a0", "a2"]
    with pytest.raises(BrowseError, match="no samples are failures, label unlabelled"):
        b.set_cell("failures")


def test_an_empty_combination_of_the_new_filters_is_refused_and_the_view_stays():
    b = Browser(PREDS, index=FakeIndex(FACTS), label_of=lambda r: None)
    b.set_cell("TN")
    before = (b.view, ids(b), b.pos)
    with pytest.raises(BrowseError, match="no samples are TN, top-1 right"):
        b.set_top1("right")
    with pytest.raises(BrowseError, match="no samples are TN, suggested AE"):  # failures only
        b.set_category("AE")
    with pytest.raises(BrowseError, match="no samples are TN, p 0.50-1.00"):
        b.set_p_range(0.5, 1.0)
    with pytest.raises(BrowseError, match="no samples are TN, label ER"):
        b.set_label("ER")
    assert (b.view, ids(b), b.pos) == before
    for bad, match in ((lambda: b.set_top1("maybe"), "top-1 is one of any, right, wrong"),
                       (lambda: b.set_category("XYZ"), "a suggested category is one of"),
                       (lambda: b.set_label("nice"), "a label is one of"),
                       (lambda: b.set_p_range(0.7, 0.2), "0 <= low <= high <= 1"),
                       (lambda: b.set_p_range(-0.1, 0.2), "0 <= low <= high <= 1")):
        with pytest.raises(BrowseError, match=match):
            bad()
    assert (b.view, ids(b), b.pos) == before
    b.set_cell("all")
    b.step(4)
    b.set_top1("wrong")
    with pytest.raises(BrowseError, match="a4 is a FN of confidence .* which the filters "
                                          "'all, top-1 wrong' hide"):
        b.go_to("a4")
    assert b.current.id == "a5"


def test_a_view_of_a_part_done_index_holds_its_scenes_and_a_refresh_all():
    index = FakeIndex(FACTS[:3] + [None] * 3, done=3)
    b = Browser(PREDS, index=index)
    b.set_top1("wrong")                                 # a1 and a2 are known wrong so far
    assert ids(b) == ["a1", "a2"] and b.partial == (3, 6)
    assert b.filters == "all, top-1 wrong (in the 3 of 6 scenes scored so far)"
    b.set_cell("TN")
    with pytest.raises(BrowseError, match=r"no samples are TN, top-1 right \(in the 3 of 6 "
                                          r"scenes scored so far\)"):
        b.set_top1("right")
    b.set_cell("all")
    b.step(1)                                           # a2
    b.set_top1(ANY)
    b.set_sort("margin ascending (most beaten first)")  # the unscored come last, file order
    assert ids(b) == ["a1", "a2", "a0", "a3", "a4", "a5"] and b.current.id == "a2"
    b.set_top1("wrong")
    index.facts[:], index.done = FACTS, 6
    assert b.partial == (3, 6)                          # made before: stale until refreshed
    b.refresh()
    assert ids(b) == ["a1", "a2", "a5", "a3"] and b.current.id == "a2" and b.partial is None
    assert b.filters == "all, top-1 wrong"
    plain = Browser(PREDS)
    assert plain.sorts == list(SORTS)
    with pytest.raises(BrowseError, match="does not compute"):
        plain.set_top1("wrong")
    with pytest.raises(BrowseError, match="unknown order 'margin ascending"):
        plain.set_sort("margin ascending (most beaten first)")
    with pytest.raises(BrowseError, match="needs a label store"):
        plain.set_label("unlabelled")


def test_a_page_filtering_part_way_is_refreshed_when_the_index_is_done(server, source):  # noqa: F811
    lock = threading.Lock()
    index = SceneIndex(source, lock)
    index.listen(lambda: index.stopping.set() if index.done == 2 else None)
    index.run()                                         # stops after two scenes
    assert index.done == 2 and index.progress == f"top-1 for 2 of {index.total} scenes"
    page = DatasetPage(server.gui, server.scene, source, lock, index=index)
    assert "top-1 for 2 of" in page.index_line.content
    page.order.value = "margin ascending (most beaten first)"
    assert f"in the 2 of {index.total} scenes scored so far" in page.status.content
    shown = page.view.prediction.id
    index.stopping.clear()
    index.run()                                         # the rest; the last notice refreshes
    assert index.complete and page.browser.partial is None
    assert "so far" not in page.status.content and page.view.prediction.id == shown
    margins = [index.facts[i].margin for i in page.browser.order]
    assert margins == sorted(margins)
    page.close()


def test_margin_puts_the_most_beaten_first_and_confidence_orders_by_max_p_1_minus_p():
    b = Browser(PREDS, index=FakeIndex(FACTS))
    assert b.sorts == list(SORTS) + list(INDEX_SORTS)
    b.step(2)                                           # a2
    b.set_sort("margin ascending (most beaten first)")
    assert ids(b) == ["a1", "a4", "a2", "a5", "a3", "a0"] and b.current.id == "a2"
    b.set_sort("confidence ascending (least sure first)")
    assert ids(b) == ["a4", "a3", "a1", "a0", "a2", "a5"] and b.current.id == "a2"
    b.set_sort("confidence descending (surest first)")
    assert ids(b) == ["a5", "a0", "a2", "a1", "a3", "a4"]   # a0 and a2 tie at 0.9
    b.set_cell("FN")
    assert ids(b) == ["a1", "a4"]                       # confidence 0.8, then 0.55


def test_margin_is_the_candidates_p_minus_the_best_others():
    assert margin(np.array([0.2, 0.9, 0.5]), 1) == pytest.approx(0.4)
    assert margin(np.array([0.2, 0.9, 0.5]), 2) == pytest.approx(-0.4)
    assert margin(np.array([0.9, 0.9]), 0) == 0.0
    assert margin(np.array([0.3]), 0) == pytest.approx(0.3)


def test_the_index_scores_as_a_fresh_scorer_and_as_the_page_does(server, source):  # noqa: F811
    lock = threading.Lock()
    index = SceneIndex(source, lock)
    seen = []
    index.listen(lambda: seen.append(index.done))
    assert index.progress == f"top-1 for 0 of {index.total} scenes" and not index.complete
    index.run()
    assert index.complete and seen == list(range(1, index.total + 1))
    assert index.total == len({(r.image_file, r.instruction) for r in source.predictions})
    scorer = source.scorer
    for i, r in enumerate(source.predictions):
        scene = source.scene(r)
        probs = scorer.score(scorer.prepare(scene), r.instruction).probs
        f = index.facts[i]
        assert f.p == float(probs[r.cand_idx])
        assert f.right == top1(probs, scene.boxes, r.target_box).correct
        assert f.margin == pytest.approx(probs[r.cand_idx] - np.delete(probs, r.cand_idx).max())
        assert (f.category is None) == (not r.is_failure)
    page = DatasetPage(server.gui, server.scene, source, lock, index=index)
    for _ in range(6):
        i = page.browser.order[page.browser.pos]
        assert page.view.p == index.facts[i].p
        page.step(1)
    assert "top-1 for" in page.index_line.content
    page.top1.value = "wrong"                           # as if picked in the dropdown
    assert all(not index.facts[i].right for i in page.browser.order)
    page.order.value = "margin ascending (most beaten first)"
    margins = [index.facts[i].margin for i in page.browser.order]
    assert margins == sorted(margins) and "top-1 wrong" in page.status.content
    page.close()
    assert page._index_moved not in index.listeners and len(index.listeners) == 1


def test_a_tile_is_found_at_every_point_inside_it_and_none_in_the_gaps():
    g = GridLayout(cols=4, rows=3, tile_w=100, tile_h=60, caption=20, gap=10)
    assert g.size == (450, 280) and g.per_page == 12
    assert g.origin(0) == (10, 10) and g.origin(5) == (120, 100)
    for slot in range(12):
        x, y = g.origin(slot)
        assert g.slot_at(x, y) == slot
        assert g.slot_at(x + 99.5, y + 79.5) == slot         # the caption is the tile's too
        assert g.slot_at(x - 1, y) is None and g.slot_at(x, y - 1) is None
        assert g.slot_at(x + 100, y) is None and g.slot_at(x, y + 80) is None
    for x, y in ((-5, 20), (20, -5), (450, 20), (20, 280), (1e6, 1e6)):
        assert g.slot_at(x, y) is None
    assert [g.page_of(p) for p in (0, 11, 12, 25)] == [0, 0, 1, 2]
    with pytest.raises(ValueError, match="at least one tile"):
        GridLayout(cols=0)


def test_a_tile_crops_round_both_boxes_target_green_candidate_blue():
    image = np.full((300, 400, 3), 128, np.uint8)
    target, cand = np.array([100.0, 100, 160, 140]), np.array([200.0, 120, 240, 200])
    x1, y1, x2, y2 = crop_box(np.stack([target, cand]), 400, 300)
    assert x1 < 100 and y1 < 100 and x2 > 240 and y2 > 200
    assert (x1, y1) >= (0, 0) and (x2, y2) <= (400, 300)
    assert list(crop_box(np.array([[0.0, 0, 400, 300]]), 400, 300)) == [0, 0, 400, 300]
    tile = sample_tile(image, target, cand, "s1 p=0.500", 160, 120, caption_height=20)
    assert tile.shape == (140, 160, 3)
    colours = {tuple(c) for c in tile.reshape(-1, 3)}
    assert tuple(GREEN) in colours and tuple(BLUE) in colours
    assert np.any(tile[120:] < 100)                      # caption text


def test_the_image_cache_reads_each_image_once_and_forgets_the_oldest():
    reads = []

    def load(name):
        reads.append(name)
        return np.zeros((4, 4, 3), np.uint8)

    cache = ImageCache(load, size=2)
    for name in ("a", "b", "a", "b", "a", "c", "a", "b"):
        cache.get(name)
    assert reads == ["a", "b", "c", "b"]                  # "b" was the oldest when "c" came


def test_the_grid_shows_the_views_tiles_and_a_click_opens_one(server, source):  # noqa: F811
    lock = threading.Lock()
    index = SceneIndex(source, lock)
    index.run()
    reads = []
    page = DatasetPage(server.gui, server.scene, source, lock, index=index)
    load = page.images.load
    page.images.load = lambda name: reads.append(name) or load(name)
    page.top1.value = "wrong"
    wrong = list(page.browser.order)
    assert len(wrong) > page.layout.per_page, "the toy split needs two pages of wrong top-1"
    page.grid.value = True                               # as if ticked
    assert page.grid_on and page.image.size == page.layout.size
    assert "grid page 1 of" in page.status.content
    assert len(reads) == len({source.predictions[i].image_file for i in wrong[:12]})
    page.step(1)                                         # N: the next page
    assert page.browser.pos == page.layout.per_page
    x, y = page.layout.origin(2)
    page._clicked(x + 5, y + 5)                           # the third tile of page 2
    assert not page.grid_on and not page.grid.value
    assert page.browser.order[page.browser.pos] == wrong[page.layout.per_page + 2]
    assert page.view.prediction.id == source.predictions[wrong[14]].id
    assert f"<b>{page.view.prediction.id}</b> in" in page.status.content
    h, w = page.view.canvas().shape[:2]
    assert page.image.size == (w, h)                     # the picture is back
    page.step(1)
    assert page.browser.pos == 15                        # grid off: one sample at a time


def test_the_label_filter_reads_the_store_and_this_tabs_saves(server, source, tmp_path):  # noqa: F811
    store = LabelStore(tmp_path / "labels.sqlite")
    labeller = Labeller(store, source.key, "test tab")
    page = DatasetPage(server.gui, server.scene, source, threading.Lock(), failures=True,
                       labeller=labeller)
    first = page.view.prediction
    page.choose("ER")
    assert page.save()
    page.label_filter.value = "ER"
    assert [source.predictions[i].id for i in page.browser.order] == [first.id]
    page.label_filter.value = "AE"                       # none: refused, the filter stays
    assert "no samples are failures, label AE" in page.nav.content
    assert page.label_filter.value == "ER"
    page.label_filter.value = "unlabelled"
    assert first.id not in {source.predictions[i].id for i in page.browser.order}
    second = page.view.prediction
    page.choose("OOV")
    assert page.save()
    page.label_filter.value = "OOV"                      # this tab's save, without rereading
    assert [source.predictions[i].id for i in page.browser.order] == [second.id]
    store.close()


def test_the_p_range_slider_filters_and_a_refused_range_springs_back(server, source):  # noqa: F811
    page = DatasetPage(server.gui, server.scene, source, threading.Lock())
    page.p_range.value = (0.6, 1.0)
    assert all(0.6 <= source.predictions[i].p for i in page.browser.order)
    assert "p 0.60-1.00" in page.status.content
    page.cell.value = next(lab for lab, c in page.labels_of.items() if c == "TN")
    assert "no samples are TN, p 0.60-1.00" in page.nav.content   # a TN has p <= 0.5
    page.p_range.value = (0.0, 1.0)
    page.cell.value = next(lab for lab, c in page.labels_of.items() if c == "TN")
    page.p_range.value = (0.7, 0.9)
    assert "no samples are TN, p 0.70-0.90" in page.nav.content
    assert tuple(page.p_range.value) == (0.0, 1.0)
    assert page.top1 is None and page.browser.sorts == list(SORTS)   # no index: not offered
    page.grid.value = True
    canvas = grid_canvas(page.layout, [page.browser.current], page.images, current=0)
    assert canvas.shape[:2] == page.layout.size[::-1]


def test_a_failing_listener_does_not_stop_the_index_and_a_failing_scene_is_said(source):  # noqa: F811
    index = SceneIndex(source, threading.Lock())
    calls = []

    def closed_tab():
        calls.append(index.done)
        raise RuntimeError("this tab is gone")

    index.listen(closed_tab)
    index.start()
    index.thread.join(timeout=60)
    assert index.complete and calls == list(range(1, index.total + 1))
    broken = SceneIndex(source, threading.Lock())

    def boom(*args):
        raise RuntimeError("boom")

    broken._facts = boom
    broken.start()
    broken.thread.join(timeout=60)
    assert not broken.complete and broken.progress == (f"top-1 for 0 of {broken.total} "
                                                       f"scenes (stopped: RuntimeError: boom)")


def test_a_held_index_scores_nothing_until_the_hold_ends(source):  # noqa: F811
    """A page's step holds the index, so the user's scoring does not share the cores."""
    index = SceneIndex(source, threading.Lock())
    index.hold(60.0)
    index.start()
    index.thread.join(timeout=0.5)
    assert index.done == 0 and index.thread.is_alive()
    index.held_until = 0.0                 # the hold ends
    index.thread.join(timeout=120)
    assert index.complete
