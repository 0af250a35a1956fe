"""The pictures both front ends draw (drawing/): palette, boxes and their tags, heatmaps."""

import cv2
import numpy as np
import pytest

from drawing.boxes import NOTE, box_tags, draw_boxes, draw_sample, note_rect, tint_regions
from drawing.curves import SERIES, line_chart
from drawing.heatmap import heatmap
from drawing.labels import overlaps, place_labels
from drawing.legend import LEGEND_WIDTH, attention_legend
from drawing.palette import BLUE, GREEN, SUGGESTED, colours
from drawing.text import ascii_text, tag


def test_colours_follow_opencv_viridis():
    ref = cv2.applyColorMap(np.array([[0], [128], [255]], np.uint8), cv2.COLORMAP_VIRIDIS)
    assert np.array_equal(colours([0.0, 128 / 255, 1.0]), ref[:, 0, ::-1])
    assert np.array_equal(colours([-1.0, 2.0]), colours([0.0, 1.0]))


def test_boxes_are_outlined_in_their_probability_colour_and_dimmed_or_hidden_below_threshold():
    img = np.zeros((200, 200, 3), np.uint8)
    boxes = np.array([[20, 20, 80, 80], [120, 120, 180, 180]], np.float32)
    probs = np.array([0.9, 0.2])
    out = draw_boxes(img, boxes, probs, threshold=0.5, best=0)
    assert np.array_equal(out[50, 20], colours([0.9])[0])          # left edge of box 0
    dim = out[150, 120]
    assert dim.any() and not np.array_equal(dim, colours([0.2])[0])  # dimmed, not hidden
    hidden = draw_boxes(img, boxes, probs, threshold=0.5, hide_below=True, best=0)
    assert not hidden[150, 120].any()
    assert not draw_boxes(img, boxes, None)[150, 150].any()       # inside stays clean


def test_a_sample_draws_its_scene_by_p_the_named_regions_and_the_pair_on_top():
    img = np.zeros((300, 300, 3), np.uint8)
    boxes = np.array([[20, 20, 80, 80], [120, 120, 180, 180], [200, 20, 260, 80]], np.float32)
    target = np.array([120, 120, 180, 180], np.float64)       # region 1 is the target ...
    out = draw_sample(img, boxes, np.array([0.9, 0.8, 0.7]), 1, target, "r1", best=0,
                      named={2: "AE"})
    assert np.array_equal(out[50, 20], colours([0.9])[0])          # ... the others by p
    assert np.array_equal(out[50, 200], colours([0.7])[0])
    assert np.array_equal(out[150, 120], BLUE)                     # ... the candidate on top
    assert np.array_equal(out[150, 118], GREEN)                    # ... of the green target
    assert np.array_equal(out[50, 196], SUGGESTED)                 # region 2 framed outside
    assert not np.all(out[50, 16] == SUGGESTED)                    # region 0 is not named


def test_tint_darkens_unattended_pixels_and_keeps_attended_ones_bright():
    img = np.full((100, 100, 3), 200, np.uint8)
    out = tint_regions(img, np.array([[0, 0, 50, 50], [50, 50, 100, 100]]),
                              np.array([1.0, 0.0]))
    assert out[25, 25].mean() > 2 * out[75, 75].mean()


def test_heatmap_has_room_for_labels_and_marks_the_max_brightest():
    m = np.zeros((5, 5))
    m[1, 3] = 1.0
    img = heatmap(m, [f"r{i}" for i in range(5)], [f"c{i}" for i in range(5)])
    cell = 18
    assert img.shape[0] > 5 * cell and img.shape[1] > 5 * cell
    assert img.shape[0] - 4 - 5 * cell > 10      # a label band above the grid
    top, left = img.shape[0] - 4 - 5 * cell, img.shape[1] - 4 - 5 * cell
    hot = img[top + cell + cell // 2, left + 3 * cell + cell // 2]
    cold = img[top + cell // 2, left + cell // 2]
    assert hot.astype(int).sum() > cold.astype(int).sum() + 300


def test_labels_with_non_ascii_text_still_render():
    img = heatmap(np.eye(2), ["[CLS]", "赤"], ["a", "🤖"])
    assert img.ndim == 3 and ascii_text("赤い") == "??"


def test_tags_stay_inside_the_image():
    img = np.zeros((100, 100, 3), np.uint8)
    tag(img, "a long label", (95, 2), (255, 255, 255), 0.4)   # would leave it right and above
    ys, xs = np.nonzero(img.any(axis=2))
    assert xs.max() < 100 and ys.min() == 0 and xs.min() < 95


def test_a_hidden_attention_legend_is_blank_and_as_wide():
    shown, hidden = attention_legend(600), attention_legend(600, shown=False)
    assert shown.shape == hidden.shape and shown.shape[1] == LEGEND_WIDTH
    assert (hidden == 255).all() and not (shown == 255).all()


def test_line_chart_draws_every_curve_in_its_colour_and_refuses_ragged_curves():
    img = line_chart({"falls": np.array([1.0, 0.5, 0.0]), "flat": np.array([0.5, 0.5, 0.5])})
    assert img.shape == (360, 480, 3) and img.dtype == np.uint8
    for colour in SERIES[:2]:
        assert (img == colour).all(-1).sum() > 100
    assert not (img == SERIES[2]).all(-1).any()
    with pytest.raises(ValueError, match="one length"):
        line_chart({"a": np.zeros(3), "b": np.zeros(4)})
    with pytest.raises(ValueError, match="finite"):
        line_chart({"a": np.array([0.0, np.nan])})


def test_tags_take_the_first_free_spot_and_never_cover_one_another():
    boxes = np.array([[10, 40, 60, 90], [12, 42, 62, 92], [14, 44, 64, 94], [15, 45, 65, 95],
                      [16, 46, 66, 96], [17, 47, 67, 97]], np.float64)
    sizes = {k: (30, 10) for k in range(6)}
    placed = place_labels(boxes, sizes, [3, 0, 1, 2, 4, 5], (200, 200))
    assert placed[3] == (15, 45, 45, 55)               # inside the top edge, first in order
    assert placed[0] == (10, 30, 40, 40)               # above: inside is taken
    rects = list(placed.values())
    assert not any(overlaps(a, b) for i, a in enumerate(rects) for b in rects[i + 1:])
    crowded = place_labels(boxes, sizes, range(6), (100, 100), reserved=[(0, 0, 100, 100)])
    assert crowded == {}                                # no free spot: left untagged


def test_a_tag_at_the_image_edge_is_shifted_inside():
    placed = place_labels(np.array([[90, 0, 100, 10]]), {0: (30, 10)}, [0], (50, 100))
    x1, y1, x2, y2 = placed[0]
    assert x2 <= 100 and y1 >= 0


def test_draw_boxes_draws_the_tags_where_box_tags_places_them():
    img = np.zeros((300, 300, 3), np.uint8)
    boxes = np.array([[20, 40, 200, 200], [24, 44, 204, 204], [100, 100, 280, 280]], np.float64)
    probs = np.array([0.9, 0.95, 0.1])
    tags = box_tags(boxes, probs, img.shape, threshold=0.5, best=1, selected=0)
    assert set(tags) == {0, 1}                     # the low-p box gets no tag
    assert tags[1][0].startswith("BEST r1")
    out = draw_boxes(img, boxes, probs, threshold=0.5, best=1, selected=0)
    for k, (_, (_, _, x2, y2)) in tags.items():
        assert np.array_equal(out[y2 - 1, x2 - 1], colours([probs[k]])[0])


def test_low_p_outlines_show_on_black_and_on_white():
    boxes = np.array([[20, 20, 80, 80]], np.float64)
    for background in (0, 255):
        img = np.full((100, 100, 3), background, np.uint8)
        edge = draw_boxes(img, boxes, np.array([0.02]), threshold=0.5)[50, 17:24].astype(int)
        assert np.abs(edge - background).sum(axis=1).max() > 300, edge


def test_tints_of_overlapping_boxes_do_not_add_up():
    img = np.full((100, 100, 3), 200, np.uint8)
    out = tint_regions(img, np.array([[0, 0, 60, 60], [30, 30, 90, 90]]), np.array([1.0, 1.0]))
    assert np.array_equal(out[45, 45], out[10, 10])     # overlap == one box at that weight
    assert np.array_equal(out[45, 45], out[80, 80])


def test_a_note_is_drawn_along_the_top_and_tags_keep_clear_of_it():
    img = np.zeros((200, 300, 3), np.uint8)
    boxes = np.array([[100, 0, 200, 100]], np.float64)
    note = "no box above p 0.5"
    rect = note_rect(img.shape, note)
    tags = box_tags(boxes, np.array([0.3]), img.shape, threshold=0.5, best=0, selected=0,
                    note=note)
    assert not overlaps(tags[0][1], rect)
    out = draw_boxes(img, boxes, np.array([0.3]), threshold=0.5, best=0, selected=0, note=note)
    assert np.array_equal(out[rect[1] + 1, rect[0] + 1], NOTE)


def test_a_sample_s_own_tags_and_the_p_tags_never_cover_each_other():
    from drawing.boxes import sample_tags
    from drawing.labels import overlaps
    rng = np.random.default_rng(4)
    for _ in range(30):
        xy = rng.uniform(0, 220, (12, 2))
        boxes = np.concatenate([xy, xy + rng.uniform(20, 60, (12, 2))], 1)
        probs = rng.uniform(0, 1, 12)
        own = sample_tags(boxes, 3, boxes[3] + 2, "r3 0.912", {5: "ER"}, (300, 300, 3), 0.45)
        assert [text for text, _, _ in own] == ["r3 0.912", "target", "ER"]
        reserved = [rect for _, rect, _ in own]
        tags = box_tags(boxes, probs, (300, 300, 3), threshold=0.0, best=int(probs.argmax()),
                        skip=3, reserved=reserved)
        assert tags
        for _, rect in tags.values():
            assert not any(overlaps(rect, r) for r in reserved)
