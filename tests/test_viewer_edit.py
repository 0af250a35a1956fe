"""The interactive page's box editing on a real viser server (no browser): every edit rescans
and rescores the scene, so the table equals a fresh Scorer.score of the edited boxes; a refused
edit changes nothing; regions go out and come back in the --regions format."""

import json

import numpy as np
import pytest

from core_model import Scene
from viewer.regions import load_regions

from .test_viewer import checkpoint, make_page, scorer, server, small_scene, table_probs  # noqa: F401

TEXT = "pick up the box"


def fresh_probs(scorer, boxes):  # noqa: F811
    scene = small_scene()
    return scorer.score(Scene(boxes=boxes, image=scene.image), TEXT).probs


def test_a_drawn_box_is_scored_selected_and_ranked_with_the_rest(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    assert page.apply_edit(lambda e: e.add((200, 150, 300, 230)), "a box drawn")
    boxes = page.session.loaded.scene.boxes
    assert len(boxes) == 5 and page.session.selected == 4
    want = fresh_probs(scorer, boxes)
    assert table_probs(page) == {k: pytest.approx(float(want[k]), abs=6e-5) for k in range(5)}
    assert "5 boxes (edited)" in page.edit_panel.status.content


def test_delete_move_and_restore_rescore(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    page.pick(2)
    page.edit_panel._delete()
    assert len(page.session.loaded.scene) == 3 and "region 2 deleted" in page.edit_panel.status.content
    page.pick(0)
    page.apply_edit(lambda e: e.move(0, (20, 20, 90, 90)), "region 0 moved")
    boxes = page.session.loaded.scene.boxes
    np.testing.assert_array_equal(boxes[0], [20, 20, 90, 90])
    want = fresh_probs(scorer, boxes)
    assert table_probs(page) == {k: pytest.approx(float(want[k]), abs=6e-5) for k in range(3)}
    page.apply_edit(lambda e: e.restore(), "restored")
    np.testing.assert_array_equal(page.session.loaded.scene.boxes, small_scene().boxes)
    assert "(as proposed)" in page.edit_panel.status.content


def test_a_refused_edit_keeps_the_scene_and_says_why(server, scorer):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    before = page.session.loaded
    assert not page.apply_edit(lambda e: e.add((10, 10, 11, 200)), "a box drawn")
    assert page.session.loaded is before
    assert "Not changed" in page.edit_panel.status.content and "4 x 4" in page.edit_panel.status.content
    for k in (3, 2, 1):
        page.apply_edit(lambda e, k=k: e.delete(k), "deleted")
    assert not page.apply_edit(lambda e: e.delete(0), "deleted")
    assert "last box" in page.edit_panel.status.content and len(page.session.loaded.scene) == 1


def test_regions_go_out_and_come_back_in_the_regions_format(server, scorer, tmp_path):  # noqa: F811
    page = make_page(server, scorer)
    page.set_instruction(TEXT)
    page.apply_edit(lambda e: e.add((200, 150, 300, 230)), "a box drawn")
    saved = tmp_path / "regions.json"
    saved.write_bytes(page.edit_panel.save_regions())
    np.testing.assert_allclose(load_regions(saved).boxes, page.session.loaded.scene.boxes)
    page.apply_edit(lambda e: e.restore(), "restored")
    page.edit_panel.load_regions("regions.json", saved.read_bytes())
    np.testing.assert_allclose(page.session.loaded.scene.boxes, load_regions(saved).boxes)
    named = json.dumps({"boxes": [[0, 0, 10, 10]], "features": "/etc/passwd.npz"}).encode()
    page.edit_panel.load_regions("evil.json", named)
    assert "reads no file the browser names" in page.edit_panel.status.content
    assert len(page.session.loaded.scene) == 5
    page.edit_panel.load_regions("bad.json", b"\xff\xfe")
    assert "Not loaded" in page.edit_panel.status.content
