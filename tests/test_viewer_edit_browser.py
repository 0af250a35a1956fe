"""Box editing as a user does it, in headless Chromium: with "A drag" set to draw, a drag on
the picture adds the box under it to the candidates, ranked with the rest; the selected box
can be deleted and the proposals restored."""

import re

import numpy as np
import pytest

from viewer.edit_panel import DRAW

from .test_viewer_browser import (  # noqa: F401  (module fixtures)
    ROW,
    app,
    browser,
    choose,
    open_page,
    scorer,
    screen_point,
    shown_probs,
    the_page,
    wait_for,
)

pytestmark = pytest.mark.browser


def test_a_drag_draws_a_box_that_is_scored_and_the_proposals_come_back(
        browser, app, scorer):  # noqa: F811
    before = set(app.pages)
    page = open_page(browser, app)
    tab = the_page(app, before)
    boxes = tab.session.loaded.scene.boxes.copy()
    n = len(boxes)
    page.get_by_text("Edit boxes", exact=True).click()
    choose(page, "A drag", DRAW)
    assert wait_for(lambda: tab.edit_panel.mode.value == DRAW)
    a, b = 0, int(np.argmax(boxes[:, 0] + boxes[:, 1]))      # two boxes far apart
    (x1, y1), (x2, y2) = screen_point(page, tab, a), screen_point(page, tab, b)
    page.mouse.move(x1, y1)
    page.mouse.down()
    page.mouse.move((x1 + x2) / 2, (y1 + y2) / 2, steps=5)
    page.mouse.move(x2, y2, steps=5)
    page.mouse.up()
    assert wait_for(lambda: len(tab.session.loaded.scene) == n + 1), \
        tab.edit_panel.status.content
    centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    want = np.concatenate([np.minimum(centres[a], centres[b]), np.maximum(centres[a], centres[b])])
    drawn = tab.session.loaded.scene.boxes[n]
    scale = max(tab.session.loaded.scene.width, tab.session.loaded.scene.height)
    assert np.abs(drawn - want).max() < 0.02 * scale, (drawn, want)
    assert wait_for(lambda: n in shown_probs(page) and len(shown_probs(page)) == n + 1)
    p_new = scorer.score(tab.session.loaded.prepared, tab.session.instruction).probs[n]
    assert abs(shown_probs(page)[n] - p_new) < 6e-5
    assert tab.session.selected == n
    page.get_by_role("button", name="Delete selected box").click()
    assert wait_for(lambda: len(tab.session.loaded.scene) == n)
    page.get_by_role("button", name="Restore the proposals").click()
    assert wait_for(lambda: "(as proposed)" in tab.edit_panel.status.content)
    np.testing.assert_array_equal(tab.session.loaded.scene.boxes, boxes)
    # The server's state changes before the browser hears of it: wait for the page too.
    assert wait_for(lambda: len(page.get_by_role("button", name=ROW).all()) == n)
    assert wait_for(lambda: re.search(r"\d+ boxes \(as proposed\)", page.content()))
    page.context.close()
