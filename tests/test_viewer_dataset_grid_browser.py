"""`tdu-viewer --data ...` in headless Chromium: filter to the scenes whose top-1 is wrong, turn
the grid on, click a tile, and the page opens that tile's sample."""

import shutil
import threading

import pytest

from viewer.grid import GridLayout
from viewer.scene_index import SceneIndex
from viewer.views import IMAGE_HEIGHT

from .test_viewer_browser import ARGS, CHROMIUM, choose, wait_for
from .test_viewer_dataset import one_thread, run, source  # noqa: F401  (module fixtures)
from .test_viewer_dataset_browser import serving

pytestmark = pytest.mark.browser


def tile_on_screen(page, layout: GridLayout, slot: int) -> tuple[float, float]:
    """Where the centre of grid tile `slot` lands on screen once the page has fitted its
    camera to the grid canvas (viewer/views.py ImageView.fit_camera: the whole canvas, with
    4% to spare, centred)."""
    box = page.locator("canvas").first.bounding_box()
    width, height = layout.size
    rw, rh = IMAGE_HEIGHT * width / height, IMAGE_HEIGHT
    half_visible = 1.04 * max(rh / 2, rw / (2 * box["width"] / box["height"]))
    per_unit = box["height"] / 2 / half_visible            # screen pixels per world unit
    x, y = layout.origin(slot)
    u, v = x + layout.tile_w / 2, y + (layout.tile_h + layout.caption) / 2
    return (box["x"] + box["width"] / 2 + (u / width - 0.5) * rw * per_unit,
            box["y"] + box["height"] / 2 + (v / height - 0.5) * rh * per_unit)


def test_a_click_on_a_tile_of_the_wrong_top1_grid_opens_that_sample(run, source):  # noqa: F811
    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"browser tests need Debian's chromium at {CHROMIUM}")
    from playwright.sync_api import sync_playwright
    index = SceneIndex(source, threading.Lock())
    index.run()
    wrong = [r.id for r, f in zip(source.predictions, index.facts, strict=True) if not f.right]
    slot = 2
    assert len(wrong) > slot
    with serving(run) as url, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        page = browser.new_page(viewport={"width": 1500, "height": 950})
        page.goto(url)
        page.get_by_role("button", name="Go to id").wait_for(timeout=60_000)
        done = f"top-1 for {index.total} of {index.total} scenes"
        assert wait_for(lambda: done in page.content(), timeout=60), "the index never finished"
        page.get_by_text("Filters", exact=True).click()            # the folder opens
        choose(page, "Top-1", "wrong")
        assert wait_for(lambda: "top-1 wrong, file order" in page.content())
        assert f"1 of {len(wrong)}</b>" in page.content()
        page.get_by_label("Grid", exact=True).check()
        assert wait_for(lambda: "grid page 1 of" in page.content())
        page.wait_for_timeout(1000)                                 # the camera refits
        page.mouse.click(*tile_on_screen(page, GridLayout(), slot))
        assert wait_for(lambda: f"<b>{wrong[slot]}</b> in " in page.content()), \
            "the tile's sample did not open"
        assert f"<b>{slot + 1} of {len(wrong)}</b>" in page.content()
        assert "grid page" not in page.content()
        browser.close()
