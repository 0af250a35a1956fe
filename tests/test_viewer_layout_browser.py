"""tdu-viewer's layout in headless Chromium: the picture fills the canvas the panels leave it,
the attention matrix renders as a plotly heatmap whose hover names row, column and value, and a
layer x head grid button selects that layer and head."""

import re

import numpy as np
import pytest

from viewer.state import attention_views

from .test_viewer_browser import (  # noqa: F401  (module fixtures)
    ROW,
    app,
    browser,
    scorer,
    the_page,
    wait_for,
)

pytestmark = pytest.mark.browser


def open_at(browser, app, width: int, height: int):  # noqa: F811
    before = set(app.pages)
    page = browser.new_context(viewport={"width": width, "height": height}).new_page()
    page.goto(app.url)
    page.get_by_role("button", name=ROW).first.wait_for(timeout=60_000)
    return page, the_page(app, before)


def picture_on_screen(page, tab) -> tuple[dict, tuple[float, float, float, float]]:
    """The canvas's box and where the image mesh lands in it (x, y, w, h in page pixels), from
    the tab's camera: a pinhole looking along +z at the mesh centred on the origin."""
    canvas = page.locator("canvas").first.bounding_box()
    cam = tab.camera
    rw, rh = tab.image.world_size
    half = np.tan(float(cam.fov) / 2) * float(cam.look_at[2] - cam.position[2])
    per_unit = canvas["height"] / 2 / half
    w, h = rw * per_unit, rh * per_unit
    cx = canvas["x"] + canvas["width"] / 2 - cam.position[0] * per_unit
    cy = canvas["y"] + canvas["height"] / 2 - cam.position[1] * per_unit
    return canvas, (cx - w / 2, cy - h / 2, w, h)


def fitted(page, tab) -> bool:
    """The camera was fitted to the canvas's present shape (app.py refits when it changes; the
    docks settle after the first rows show)."""
    box = page.locator("canvas").first.bounding_box()
    aspect = float(tab.camera.aspect)
    return abs(aspect - box["width"] / box["height"]) < 0.02 \
        and abs(tab.fitted_aspect - aspect) < 0.02


@pytest.mark.parametrize("width, height", [(1600, 1000), (1280, 720)])
def test_the_picture_fills_the_canvas_and_is_wholly_visible(browser, app, width, height):  # noqa: F811
    page, tab = open_at(browser, app, width, height)
    assert wait_for(lambda: fitted(page, tab), timeout=30)
    canvas, (x, y, w, h) = picture_on_screen(page, tab)
    # the left-docked attention panel left 752 x 486 px of 1600 x 1000, 444 x 287 of 1280 x 720
    assert canvas["width"] >= 0.65 * width
    assert w >= 0.6 * width
    assert max(w / canvas["width"], h / canvas["height"]) >= 0.9     # fills one side
    assert w / h == pytest.approx(tab.image.size[0] / tab.image.size[1], rel=1e-6)
    assert canvas["x"] <= x and x + w <= canvas["x"] + canvas["width"]
    assert canvas["y"] <= y and y + h <= canvas["y"] + canvas["height"]
    page.context.close()


def test_collapsing_the_panel_column_gives_the_picture_the_window(browser, app):  # noqa: F811
    page, tab = open_at(browser, app, 1280, 720)
    page.locator(".js-plotly-plot").first.wait_for(timeout=30_000)   # the page has settled
    assert wait_for(lambda: fitted(page, tab), timeout=30)
    _, (_, _, before, _) = picture_on_screen(page, tab)
    page.get_by_role("button", name="Collapse panel area").click()
    assert wait_for(lambda: page.locator("canvas").first.bounding_box()["width"] >= 1200)
    # the canvas reports its size while the dock animates: wait for the fit to the last one
    assert wait_for(lambda: fitted(page, tab) and picture_on_screen(page, tab)[1][2]
                    >= 1.2 * before, timeout=30)
    canvas, (x, y, w, h) = picture_on_screen(page, tab)
    assert canvas["x"] <= x and x + w <= canvas["x"] + canvas["width"]
    assert canvas["y"] <= y and y + h <= canvas["y"] + canvas["height"]
    page.context.close()


def test_matrix_hover_names_row_column_and_value_and_a_grid_button_selects(
        browser, app, scorer):  # noqa: F811
    page, tab = open_at(browser, app, 1600, 1000)
    result, k = tab.session.result, tab.session.selected
    labels = result.labels
    plot = page.locator(".js-plotly-plot").first
    plot.wait_for(timeout=30_000)
    assert wait_for(lambda: page.evaluate("e => e.data && e.data[0].y.length", plot.element_handle())
                    == len(labels))
    i, j = result.layout.target, result.layout.region(k)
    matrix = attention_views(result, k, tab.session.options).matrix
    hover = page.locator(".hoverlayer .hovertext")
    shown = re.compile(r"^(\d+): (.+) → (\d+): (.+)\n([\d.]+)$")

    def hovered() -> re.Match | None:
        """The hover text once the pointer is over a cell near (i, j), placed by plotly's own
        axes each time (the panel may still settle, and a redraw drops the hover)."""
        x, y = page.evaluate("([e, i, j]) => { const l = e._fullLayout, "
                             "b = e.getBoundingClientRect(); return [b.x + l.xaxis._offset + "
                             "l.xaxis.l2p(j), b.y + l.yaxis._offset + l.yaxis.l2p(i)]; }",
                             [plot.element_handle(), i, j])
        page.mouse.move(x - 40, y - 40)
        page.mouse.move(x, y)
        lines = hover.locator("tspan.line").all_text_contents()   # plotly's <br>
        return shown.search("\n".join(t.strip() for t in lines))
    found = wait_for(hovered)
    assert found, hover.all_text_contents()
    r, c = int(found[1]), int(found[3])          # the cell the pointer is on
    assert (found[2], found[4].strip()) == (labels[r], labels[c])
    assert found[5] == f"{matrix[r, c]:.4f}"
    assert page.locator(".modebar-btn[data-title='Zoom in']").count() >= 1   # the modebar shows
    assert page.locator(".modebar-btn[data-title='Share chart...']").count() == 0  # no upload

    page.get_by_text("Every layer x head", exact=True).click()
    assert tab.attention.grid_of is None              # not drawn until asked for
    page.get_by_text("Draw the grid", exact=True).click()
    assert wait_for(lambda: tab.attention.grid_on.value and tab.attention.grid_of is not None)
    grid = page.locator(".js-plotly-plot").nth(1)
    grid.wait_for(timeout=30_000)
    cells = scorer.config.num_layers * scorer.config.num_heads
    assert wait_for(lambda: page.evaluate("e => e.data && e.data.length", grid.element_handle())
                    == cells)
    page.get_by_role("button", name="head 2", exact=True).nth(1).click()    # layer 1's row
    assert wait_for(lambda: (tab.session.options.layer, tab.session.options.head) == (1, 2))
    assert wait_for(lambda: "layer <b>1</b>, head <b>2</b>" in page.content())
    assert tab.attention.layer.value == "layer 1" and tab.attention.head.value == "head 2"
    page.context.close()
