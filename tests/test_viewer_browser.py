"""tdu-viewer in headless Chromium: what the page shows is what the Scorer computes."""

import re
import shutil
import socket
import time

import numpy as np
import pytest

from core_model import InstructionTokenizer, Scorer
from viewer.app import StartScene, ViewerApp
from viewer.state import ViewOptions, attention_views
from viewer.views import TOP_BARS

from .test_viewer import real_scene, spread_demo_model

pytestmark = pytest.mark.browser
CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
INSTRUCTION_INPUT = "xpath=//label[normalize-space()='Instruction']/ancestor::*[.//input][1]//input"
ROW = re.compile(r"^\d+\. region \d+ · p=")
FIRST = "grab the red can in the upper left box"


@pytest.fixture(scope="module")
def browser():
    if shutil.which(CHROMIUM) is None:
        pytest.fail(f"browser tests need Debian's chromium at {CHROMIUM}")
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def scorer() -> Scorer:
    return Scorer(spread_demo_model(), InstructionTokenizer())


@pytest.fixture(scope="module")
def app(scorer):
    scene = real_scene()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = ViewerApp(scorer, StartScene(scene, "photo", [FIRST, "pick up the blue box"]),
                    port=port)
    yield app
    app.stop()


def open_page(browser, app):
    page = browser.new_context(viewport={"width": 1500, "height": 950}).new_page()
    page.goto(app.url)
    page.get_by_role("button", name=ROW).first.wait_for(timeout=60_000)
    return page


def shown_probs(page) -> dict[int, float]:
    out = {}
    for label in page.get_by_role("button", name=ROW).all_inner_texts():
        k, p = re.match(r"\d+\. region (\d+) · p=([\d.]+)", label.strip()).groups()
        out[int(k)] = float(p)
    return out


def wait_for(check, timeout=15.0):
    """Poll until `check()` returns something truthy (the page updates asynchronously)."""
    end = time.monotonic() + timeout
    while True:
        value = check()
        if value or time.monotonic() > end:
            return value
        time.sleep(0.2)


def agrees(page, probs: np.ndarray) -> bool:
    shown = shown_probs(page)
    return len(shown) == len(probs) and all(abs(shown[k] - probs[k]) < 6e-5 for k in shown)


def choose(page, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def bar_values(page, css: str) -> np.ndarray:
    return np.array([float(t) for t in page.locator(f"table.{css} td.v").all_inner_texts()])


def bars_show(page, css: str, want: np.ndarray) -> bool:
    got = bar_values(page, css)
    return got.shape == want.shape and np.allclose(got, want, atol=6e-5)


def the_page(app, before: set[int]):
    """The InteractivePage of the tab that connected last."""
    new = wait_for(lambda: set(app.pages) - before)
    return app.pages[max(new)]


def test_page_agrees_with_the_scorer(browser, app, scorer, tmp_path):
    before = set(app.pages)
    page = open_page(browser, app)
    tab = the_page(app, before)
    prepared = tab.session.loaded.prepared

    first = scorer.score(prepared, FIRST, attention=True)
    assert wait_for(lambda: agrees(page, first.probs)), shown_probs(page)

    # typing rescores (debounced) and the new numbers are the scorer's for the new text
    box = page.locator(INSTRUCTION_INPUT)
    box.fill("pick up the")
    box.press_sequentially(" white tissue box", delay=30)
    second = scorer.score(prepared, "pick up the white tissue box", attention=True)
    assert not np.allclose(first.probs, second.probs, atol=1e-3)
    assert wait_for(lambda: agrees(page, second.probs)), shown_probs(page)

    # pick a row that is not the best: the attention panel follows it
    k = second.ranked()[2]
    page.get_by_role("button", name=re.compile(rf"^3\. region {k} · p=")).click()
    assert wait_for(lambda: tab.session.selected == k)
    choose(page, "Layer", "layer 1")
    choose(page, "Head", "head 2")
    word = 4
    choose(page, "Word", f"{word}: {second.encoding.pieces[word]}")
    want = attention_views(second, k, ViewOptions(layer=1, head=2, word=word))
    largest = np.sort(want.word_regions)[::-1][:TOP_BARS]          # word -> regions: top k
    assert wait_for(lambda: bars_show(page, "tdu-w2r", largest)), bar_values(page, "tdu-w2r")
    assert bars_show(page, "tdu-r2w", want.target_words)
    choose(page, "Layer", "rollout")
    want = attention_views(second, k, ViewOptions(layer="rollout", head=2, word=word))
    assert wait_for(lambda: bars_show(page, "tdu-r2w", want.target_words)), \
        bar_values(page, "tdu-r2w")

    # a click on a box in the image selects it
    target = second.ranked()[-1]
    x, y = screen_point(page, tab, target)
    page.mouse.click(x, y)
    assert wait_for(lambda: tab.session.selected == target), tab.session.selected
    assert wait_for(lambda: f"selected <b>region {target}</b>" in page.content())

    # a bad upload gets a message in the page, and the page keeps working
    bad = tmp_path / "notes.png"
    bad.write_bytes(b"this is not an image")
    page.locator("input[type=file]").first.set_input_files(str(bad))
    page.get_by_text("Upload refused").first.wait_for(timeout=15_000)
    assert "is not a PNG, JPEG, BMP, WebP or TIFF image" in page.content()
    box.fill("grab the black jar")
    third = scorer.score(prepared, "grab the black jar")
    assert wait_for(lambda: agrees(page, third.probs))
    page.context.close()


def screen_point(page, tab, k: int) -> tuple[float, float]:
    """Where box k's centre lands on screen, from the tab's camera (pinhole, looking at +z)."""
    view, cam = tab.image, tab.camera
    ld = tab.session.loaded
    x1, y1, x2, y2 = ld.boxes[k]
    u, v = (x1 + x2) / 2, (y1 + y2) / 2
    rw, rh = view.world_size
    wx, wy = (u / view.size[0] - 0.5) * rw, (v / view.size[1] - 0.5) * rh
    dist = float(cam.look_at[2] - cam.position[2])
    half = np.tan(float(cam.fov) / 2) * dist
    canvas = page.locator("canvas").first.bounding_box()
    ndc_x = (wx - cam.position[0]) / (half * float(cam.aspect))
    ndc_y = (wy - cam.position[1]) / half
    return (canvas["x"] + canvas["width"] * (0.5 + ndc_x / 2),
            canvas["y"] + canvas["height"] * (0.5 + ndc_y / 2))


def test_two_tabs_keep_their_own_instruction_and_selection(browser, app, scorer):
    before = set(app.pages)
    a = open_page(browser, app)
    tab_a = the_page(app, before)
    before = set(app.pages)
    b = open_page(browser, app)
    tab_b = the_page(app, before)
    assert tab_a is not tab_b
    b.locator(INSTRUCTION_INPUT).fill("pick up the yellow mustard bottle")
    want_b = scorer.score(tab_b.session.loaded.prepared, "pick up the yellow mustard bottle")
    assert wait_for(lambda: agrees(b, want_b.probs))
    pick = want_b.ranked()[1]
    b.get_by_role("button", name=re.compile(rf"^2\. region {pick} · p=")).click()
    assert wait_for(lambda: tab_b.session.selected == pick)

    want_a = scorer.score(tab_a.session.loaded.prepared, FIRST)
    assert a.locator(INSTRUCTION_INPUT).input_value() == FIRST
    assert agrees(a, want_a.probs)
    assert tab_a.session.selected == want_a.best and tab_a.instruction.text.value == FIRST
    a.context.close()
    b.context.close()


def test_three_instructions_typed_quickly_show_only_the_last_ranking(browser, app, scorer):
    """Latest wins: once the server has the last of three quick instructions, it draws no
    ranking but that one's (a result for a text typed over since is dropped), and the page
    ends on it."""
    texts = ["pick up the blue box", "grab the green cup on the left",
             "take the white box in the lower right"]
    before = set(app.pages)
    page = open_page(browser, app)
    tab = the_page(app, before)
    drawn, redraw = [], tab.redraw

    def logged_redraw(*args, **kwargs) -> None:   # (texts typed so far, the text drawn)
        drawn.append((tab.typed, tab.session.instruction))
        redraw(*args, **kwargs)
    tab.redraw = logged_redraw
    box = page.locator(INSTRUCTION_INPUT)
    for text in texts:
        box.fill(text)
        time.sleep(0.05)            # faster than the debounce, as a user who pastes
    assert wait_for(lambda: page.locator(".tdu-scored").inner_text().strip() == texts[-1])
    time.sleep(0.5)                 # nothing older arrives later
    last = tab.typed
    after = [text for typed, text in drawn if typed == last]
    assert after and set(after) == {texts[-1]}, f"drawn after the last text: {drawn}"
    assert page.locator(".tdu-scored").inner_text().strip() == texts[-1]
    want = scorer.score(tab.session.loaded.prepared, texts[-1]).probs
    assert wait_for(lambda: agrees(page, want))
    page.context.close()
