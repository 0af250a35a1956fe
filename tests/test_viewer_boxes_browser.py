"""The interactive page's bugs a new user met (issue 25), in headless Chromium: an upload resets
the Word pick and the Examples, and no hint tooltip covers the Head dropdown."""

import cv2
import pytest

from .test_viewer import small_scene
from .test_viewer_browser import FIRST, app, browser, choose, open_page, scorer, the_page, wait_for  # noqa: F401  (module fixtures)

pytestmark = pytest.mark.browser


def dropdown_options(page, label: str) -> list[str]:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option").first.wait_for(timeout=10_000)
    options = [t.strip() for t in page.get_by_role("option").all_inner_texts()]
    page.keyboard.press("Escape")
    return options


def shown_word(page) -> str:
    return page.get_by_role("combobox", name="Word").input_value()


def upload(page, tmp_path, name: str) -> None:
    path = tmp_path / name
    cv2.imwrite(str(path), small_scene(3).image)
    page.locator("input[type=file]").first.set_input_files(str(path))
    page.get_by_text("proposed regions").first.wait_for(timeout=30_000)   # the upload status


def test_an_upload_resets_the_word_pick(browser, app, tmp_path):  # noqa: F811
    before = set(app.pages)
    page = open_page(browser, app)
    tab = the_page(app, before)
    word = tab.session.result.encoding.pieces[2]
    choose(page, "Word", f"2: {word}")
    assert wait_for(lambda: tab.session.options.word == 2)
    assert shown_word(page) == f"2: {word}"
    upload(page, tmp_path, "other.png")
    assert wait_for(lambda: shown_word(page) == "(none)"), shown_word(page)
    assert tab.session.options.word is None
    page.context.close()


def test_an_upload_no_longer_offers_the_bundled_examples(browser, app, tmp_path):  # noqa: F811
    page = open_page(browser, app)
    assert FIRST in dropdown_options(page, "Examples")
    upload(page, tmp_path, "another.png")
    assert wait_for(lambda: FIRST not in dropdown_options(page, "Examples"))
    offered = dropdown_options(page, "Examples")
    assert "pick up the blue box" not in offered and len(offered) > 1, offered   # generic ones
    page.context.close()


def test_no_tooltip_covers_the_head_dropdown(browser, app):  # noqa: F811
    before = set(app.pages)
    page = open_page(browser, app)
    tab = the_page(app, before)
    word = tab.session.result.encoding.pieces[1]
    choose(page, "Word", f"1: {word}")
    assert wait_for(lambda: tab.session.options.word == 1)
    page.get_by_label("Word", exact=True).hover()
    page.wait_for_timeout(1200)                    # viser opens a hint after 500 ms
    head = page.get_by_label("Head", exact=True).bounding_box()
    for tip in page.get_by_role("tooltip").all():
        box = tip.bounding_box() if tip.is_visible() else None
        if box is None:
            continue
        apart = (box["x"] + box["width"] <= head["x"] or head["x"] + head["width"] <= box["x"]
                 or box["y"] + box["height"] <= head["y"]
                 or head["y"] + head["height"] <= box["y"])
        assert apart, f"tooltip {tip.inner_text()!r} covers the Head dropdown"
    page.context.close()
