"""tdu-viewer without a browser: the display, regions files, per-tab state, page handlers."""

import json
import re
import socket
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from core_model import InstructionTokenizer, Scene, Scorer, TargetDependentUniter, make_config
from core_model.data.scene import SceneError, load_image
from core_model.model.checkpoint import save_checkpoint
from core_model.model.tokenizer import EmptyInstructionError
from core_model.scoring.attention import select, target_to_words, word_to_regions
from viewer.app import Debouncer, InteractivePage, PortTaken, StartScene, ViewerApp
from viewer.display import DISPLAY_MAX_SIDE, MAX_UPSCALE, Display
from viewer.regions import load_regions, propose_regions, scene_from_files
from viewer.state import Session, ViewOptions, attention_views, candidate_at

PHOTO = Path("/work/shared/data/pfn-pic/example-annotation.png")
PHOTO_BOXES = Path(__file__).parent / "fixtures" / "real_photo_boxes.json"
needs_photo = pytest.mark.skipif(not PHOTO.is_file(), reason="shared PFN-PIC photo not present")


def spread_demo_model(seed: int = 0) -> TargetDependentUniter:
    """The demo architecture with random weights, its head rescaled so that p(target) spreads
    over roughly 0.1-0.9 on real_scene() (plain init gives p = 0.505 everywhere)."""
    torch.manual_seed(seed)
    model = TargetDependentUniter(make_config("demo")).eval()
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.startswith("layers.") and p.ndim == 2:
                p.mul_(2)                               # peakier attention
        scorer = Scorer(model, InstructionTokenizer())
        logits = np.concatenate([scorer.score(real_scene(), text).logits
                                 for text in ("grab the red can", "pick up the blue box")])
        margin = logits[:, 1] - logits[:, 0]            # linear in the classifier's weights
        scale = 2.0 / margin.std()
        model.classifier.weight.mul_(scale)
        model.classifier.bias.mul_(scale)
        model.classifier.bias[1] -= float(margin.mean()) * scale
    return model


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory) -> Path:
    return save_checkpoint(tmp_path_factory.mktemp("ckpt"), spread_demo_model(),
                           InstructionTokenizer())


@pytest.fixture(scope="session")
def scorer(checkpoint) -> Scorer:
    return Scorer.from_checkpoint(checkpoint)


def real_scene() -> Scene:
    """The PFN-PIC photo with hand-drawn object boxes, else the bundled synthetic scene."""
    if not PHOTO.is_file():
        return scene_from_files(None, None)[0]
    boxes = list(json.loads(PHOTO_BOXES.read_text())["boxes"].values())
    return Scene(boxes=boxes, image=load_image(PHOTO))


def small_scene(seed: int = 0) -> Scene:
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    return Scene(boxes=[[10, 10, 100, 100], [40, 40, 80, 80], [150, 20, 310, 230],
                        [120, 120, 200, 200]], image=image)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- display ------------------------------------------------------------------------------------

def test_display_scales_big_images_and_maps_clicks_back():
    d = Display.fit(4000, 3000)
    assert max(d.width, d.height) == DISPLAY_MAX_SIDE
    assert d.to_image(d.width / 2, d.height / 2) == pytest.approx((2000, 1500), abs=3)
    assert d.to_image(d.width + 5, 10) is None          # on the legend
    assert Display.fit(300, 200).scale == MAX_UPSCALE   # small: enlarged
    assert Display.fit(800, 600).width == DISPLAY_MAX_SIDE


# --- regions and scenes ---------------------------------------------------------------------

def test_candidate_at_prefers_the_smallest_box_and_misses_cleanly():
    boxes = np.array([[0, 0, 100, 100], [20, 20, 40, 40]])
    assert candidate_at(boxes, 30, 30) == 1
    assert candidate_at(boxes, 70, 70) == 0
    assert candidate_at(boxes, 150, 10) is None


def test_regions_file_round_trip_with_features_and_instructions(tmp_path):
    np.savez(tmp_path / "f.npz", features=np.ones((2, 8), np.float16))
    path = tmp_path / "r.json"
    path.write_text(json.dumps({"boxes": [[0, 0, 10, 10], [5, 5, 10, 20]], "box_format": "xywh",
                                "features": "f.npz", "instructions": ["grab it"]}))
    r = load_regions(path)
    assert r.boxes.tolist() == [[0, 0, 10, 10], [5, 5, 15, 25]]
    assert r.features.shape == (2, 8) and r.features.dtype == np.float32
    assert r.instructions == ["grab it"]


@pytest.mark.parametrize("content, message", [
    ("{not json", "not readable JSON"),
    ('[[0, 0, 1, 1]]', "'boxes' list"),
    ('{"boxes": [[0, 0, 1]]}', "shape [N, 4]"),
    ('{"boxes": [[5, 5, 1, 1]]}', "no area"),
    ('{"boxes": [[0, 0, 1, 1]], "box_format": "cxcywh"}', "box_format"),
    ('{"boxes": [[0, 0, 1, 1]], "features": "missing.npz"}', "cannot be read"),
    ('{"boxes": [[0, 0, 1, 1]], "instructions": "grab"}', "list of strings"),
])
def test_bad_regions_files_are_refused_with_the_reason(tmp_path, content, message):
    path = tmp_path / "r.json"
    path.write_text(content)
    with pytest.raises(SceneError, match=re.escape(message)):
        load_regions(path)


def test_features_of_the_wrong_count_are_refused(tmp_path):
    np.savez(tmp_path / "f.npz", features=np.ones((3, 8)))
    (tmp_path / "r.json").write_text('{"boxes": [[0, 0, 1, 1]], "features": "f.npz"}')
    with pytest.raises(SceneError, match=r"need \[1, D\]"):
        load_regions(tmp_path / "r.json")


def test_boxes_outside_the_image_name_both_files(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((50, 60, 3), np.uint8))
    (tmp_path / "r.json").write_text('{"boxes": [[0, 0, 500, 40]]}')
    with pytest.raises(SceneError, match="r.json does not fit .*a.png"):
        scene_from_files(tmp_path / "a.png", tmp_path / "r.json")


@needs_photo
def test_proposed_regions_find_objects_in_the_real_photo():
    boxes = propose_regions(load_image(PHOTO))
    assert 10 <= len(boxes) <= 30
    objects = np.array(list(json.loads(PHOTO_BOXES.read_text())["boxes"].values()))
    from core_model.data.boxes import iou_matrix
    found = (iou_matrix(objects, boxes).max(axis=1) > 0.5).mean()
    assert found > 0.5, found


# --- per-tab session ------------------------------------------------------------------------

def test_session_scores_exactly_what_the_scorer_scores(scorer):
    session = Session(scorer)
    scene = small_scene()
    session.load(scene, "s")
    result = session.rescore("grab the red bottle")
    ref = scorer.score(scene, "grab the red bottle", attention=True)
    np.testing.assert_allclose(result.probs, ref.probs, atol=1e-6)
    assert session.selected == ref.best


@pytest.mark.parametrize("layer, head", [(0, 1), (1, "mean"), ("mean", 3), ("rollout", "mean")])
def test_attention_views_are_core_model_attention(scorer, layer, head):
    session = Session(scorer)
    session.load(small_scene(), "s")
    result = session.rescore("pick up the blue can")
    options = ViewOptions(layer=layer, head=head, word=2)
    k = 1
    views = attention_views(result, k, options)   # maps computed on request, for k alone
    attn = scorer.score(session.loaded.prepared, "pick up the blue can", attention=True).attention[k]
    np.testing.assert_allclose(views.matrix, select(attn, layer, head), atol=1e-6)
    np.testing.assert_allclose(views.word_regions,
                               word_to_regions(attn, result.layout, layer, head)[2], atol=1e-6)
    np.testing.assert_allclose(views.target_words,
                               target_to_words(attn, result.layout, layer, head), atol=1e-6)


def test_a_click_selects_the_box_under_it_and_a_miss_keeps_the_selection(scorer):
    session = Session(scorer)
    ld = session.load(small_scene(), "s")
    session.rescore("grab the box")
    x, y = 60 * ld.display.scale, 60 * ld.display.scale   # inside boxes 0 and 1: 1 is smaller
    assert session.pick_at(x, y) == 1 and session.selected == 1
    assert session.pick_at(ld.display.width - 1, 5) is None   # no box there
    assert session.selected == 1
    assert session.pick_at(ld.display.width + 10, 5) is None  # on the legend


def test_an_empty_instruction_clears_the_scores_instead_of_showing_stale_ones(scorer):
    session = Session(scorer)
    session.load(small_scene(), "s")
    session.rescore("grab the box")
    with pytest.raises(EmptyInstructionError):
        session.rescore("   ")
    assert session.result is None
    canvas = session.canvas()          # still drawable: grey boxes, no probabilities
    assert canvas.shape[0] == session.loaded.display.height


def test_canvas_size_does_not_change_when_a_word_is_picked(scorer):
    session = Session(scorer)
    session.load(small_scene(), "s")
    session.rescore("grab the box")
    plain = session.canvas()
    session.options.word = 1
    tinted = session.canvas()
    assert plain.shape == tinted.shape and not np.array_equal(plain, tinted)


def test_debouncer_scores_only_the_last_of_a_burst_of_keystrokes():
    calls, done = [], __import__("threading").Event()
    debounce = Debouncer(0.05, lambda text: (calls.append(text), done.set()))
    for text in ["g", "gr", "gra", "grab"]:
        debounce(text)
    assert done.wait(10)
    debounce.cancel()
    assert calls == ["grab"]
    done.clear()
    debounce("grab it")
    debounce.cancel()            # a closed tab: the pending call never runs
    assert not done.wait(0.3) and calls == ["grab"]


# --- the page's handlers, on a real viser server (no browser) -------------------------------

@pytest.fixture()
def server():
    import viser
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield srv
    srv.stop()


def make_page(server, scorer, scene=None, examples=("grab the red can", "pick up the box")):
    return InteractivePage(server.gui, server.scene, scorer,
                           StartScene(scene or small_scene(), "test scene", list(examples)))


def table_probs(page) -> dict[int, float]:
    out = {}
    for row in page.table.rows:
        rank, rest = row.label.split(". region ")
        k, p = rest.split(" · p=")
        out[int(k)] = float(p)
    return out


def test_page_table_shows_the_scorers_probabilities_ranked(server, scorer):
    page = make_page(server, scorer)
    page.set_instruction("pick up the box")
    ref = scorer.score(page.session.loaded.prepared, "pick up the box")
    shown = table_probs(page)
    assert shown == {k: pytest.approx(float(ref.probs[k]), abs=6e-5) for k in range(4)}
    labels = [r.label for r in page.table.rows]
    assert labels[0].startswith(f"1. region {ref.best} · ")
    assert page.table.rows[0].color == "pink"             # the best is selected by default


def test_page_shows_oov_pieces_and_empty_instruction_errors(server, scorer):
    page = make_page(server, scorer)
    page.set_instruction("grab the rectangle box")
    assert "tdu-split" in page.instruction.pieces.content
    assert "rec ##tangle" in page.instruction.pieces.content
    page.set_instruction("grab the 🍾 now")
    assert "tdu-unk" in page.instruction.pieces.content and "[UNK]" in page.instruction.pieces.content
    page.set_instruction("")
    assert "tdu-error" in page.instruction.pieces.content
    assert all("p=-" in r.label for r in page.table.rows)


def test_bad_uploads_leave_the_scene_and_say_why(server, scorer, tmp_path):
    page = make_page(server, scorer)
    before = page.session.loaded
    big = b"\x89PNG\r\n\x1a\n" + b"\x00\x00\x00\rIHDR" + (20000).to_bytes(4, "big") * 2 + \
        b"\x08\x02\x00\x00\x00" + b"\x00" * 64
    ok, png = cv2.imencode(".png", np.zeros((40, 40, 3), np.uint8))
    for name, data, message in [("empty.png", b"", "empty"),
                                ("notes.txt", b"hello, not an image", "not a PNG, JPEG"),
                                ("cut.png", png.tobytes()[:60], "not a readable image"),
                                ("huge.png", big, "20000 x 20000")]:
        assert not page.load_upload(name, data)
        assert message in page.upload_status.content and "refused" in page.upload_status.content
        assert page.session.loaded is before
    assert page.load_upload("ok.png", png.tobytes())
    assert page.session.loaded.name == "ok.png" and "ok.png" in page.upload_status.content
    assert page.session.result is not None


def test_a_file_name_cannot_make_the_server_read_a_local_file(server, scorer, tmp_path):
    secret = tmp_path / "secret.png"
    cv2.imwrite(str(secret), np.full((8, 8, 3), 7, np.uint8))
    ok, png = cv2.imencode(".png", np.zeros((40, 40, 3), np.uint8))
    page = make_page(server, scorer)
    name = f"![x]({secret})<img src=x onerror=alert(1)>.png"
    assert not page.load_upload(name, b"junk")
    assert "data:image" not in page.upload_status.content
    assert "&lt;img src=x" in page.upload_status.content
    assert page.load_upload(name, png.tobytes())
    for shown in (page.upload_status.content, page.status.content):
        assert "data:image" not in shown and "<img" not in shown
        assert "&lt;img src=x" in shown


def test_the_app_refuses_a_taken_port_the_share_tunnel_and_paths_outside_its_page(scorer):
    port = free_port()
    start = StartScene(small_scene(), "s", ["grab it"])
    app = ViewerApp(scorer, start, port=port)
    try:
        import viser._messages
        assert app.server.get_host() == "127.0.0.1"
        handlers = app.server._websock_server._incoming_handlers
        assert viser._messages.ShareUrlRequest not in handlers
        with pytest.raises(PortTaken, match=f"port {port} is in use"):
            ViewerApp(scorer, start, port=port)
        import http.client
        for path, status in [("/", 200), ("/../../../../etc/passwd", 404),
                             ("/%2e%2e/%2e%2e/%2e%2e/etc/passwd", 404), ("//etc/passwd", 404)]:
            conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
            conn.request("GET", path)
            assert conn.getresponse().status == status, path
            conn.close()
    finally:
        app.stop()


# --- command line ---------------------------------------------------------------------------

def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "viewer.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_cli_refuses_bad_inputs_with_one_line(tmp_path, checkpoint):
    out = run_cli("--checkpoint", str(tmp_path / "nope"))
    assert out.returncode == 2 and "is not a folder" in out.stderr
    assert "Traceback" not in out.stderr
    out = run_cli("--regions", str(tmp_path / "r.json"))
    assert out.returncode == 2 and "--regions needs --image" in out.stderr
    (tmp_path / "bad.png").write_bytes(b"")
    out = run_cli("--checkpoint", str(checkpoint), "--image", str(tmp_path / "bad.png"))
    assert out.returncode == 2 and "empty (0 bytes)" in out.stderr


def test_cli_refuses_a_scene_the_model_cannot_read_before_serving(tmp_path):
    tiny = save_checkpoint(tmp_path / "tiny", TargetDependentUniter(make_config("tiny")),
                           InstructionTokenizer())
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((60, 80, 3), np.uint8))
    out = run_cli("--checkpoint", str(tiny), "--image", str(tmp_path / "a.png"), "--port",
                  str(free_port()))
    assert out.returncode == 2 and "reads precomputed region features" in out.stderr


def test_cli_warns_loudly_when_listening_beyond_this_machine(checkpoint):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "viewer.cli", "--checkpoint", str(checkpoint),
                             "--host", "127.0.0.2", "--port", str(port), "--dtype", "bfloat16"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        while line and "tdu-viewer: serving" not in line:
            line = proc.stdout.readline()
        assert f"http://127.0.0.2:{port}/" in line
    finally:
        proc.send_signal(__import__("signal").SIGTERM)  # as a service manager stops it
        _, err = proc.communicate(timeout=60)
    assert "WARNING: listening on 127.0.0.2: anyone who can reach this machine" in err
    assert proc.returncode == 0, err


def test_the_matrix_is_added_with_its_first_figure_in_the_place_held_for_it(server, scorer):
    page = make_page(server, scorer, examples=("",))      # nothing scored: no figure yet
    matrix, grid = page.attention.matrix, page.attention.grid
    assert matrix.handle is None and grid.handle is None
    order, container = matrix.slot.order, matrix.slot._impl.parent_container_id
    assert container == page.attention.word._impl.parent_container_id   # the Attention tab
    page.set_instruction("grab the red can")
    assert matrix.handle is not None and matrix.handle.order == order
    assert matrix.handle._impl.parent_container_id == container
    assert grid.handle is None                             # the grid waits for its checkbox
    page.attention.grid_on.value = True
    page.attention._draw_grid()
    assert grid.handle is not None and grid.handle._impl.parent_container_id != container


def test_a_new_tabs_figures_follow_its_first_rows(server, scorer, monkeypatch):
    """viser sends plotly.js with the first figure, and the browser parsed it before painting
    the rows: a tab's first ranking goes out alone, its figures a moment later, once."""
    import time

    from viewer import app
    monkeypatch.setattr(app, "FIRST_FIGURES_AFTER_S", 0.3)
    page = make_page(server, scorer)
    assert page.table.rows and page.attention.matrix.handle is None
    deadline = time.monotonic() + 10
    while page.attention.matrix.handle is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert page.attention.matrix.handle is not None
    early = make_page(server, scorer)
    early.pick(1)                 # the user acts first: figures now, and the timer adds none
    assert early.attention.matrix.handle is not None
    drawn = []
    monkeypatch.setattr(early.attention, "show", lambda *a: drawn.append(a))
    time.sleep(0.6)
    assert not drawn
    page.close()
    early.close()


def test_a_new_tab_on_the_start_scene_waits_for_no_model(server, scorer, monkeypatch):
    """The app prepares the start scene and scores its first example once: a tab's first rows
    then cost no forward pass, and they are the rows a fresh scoring gives."""
    start = StartScene(small_scene(), "test scene", ["grab the red can", "pick up the box"])
    app = ViewerApp(scorer, start, port=free_port())
    try:
        fresh = make_page(server, scorer, scene=start.scene)
        calls = []
        for name in ("prepare", "score"):
            method = getattr(Scorer, name)
            monkeypatch.setattr(Scorer, name, lambda self, *a, _m=method, _n=name, **k:
                                calls.append(_n) or _m(self, *a, **k))
        page = InteractivePage(server.gui, server.scene, scorer, app.start_scene)
        assert calls == [] and table_probs(page) == table_probs(fresh)
        page.instruction.text.value = "pick up the box"
        page.set_instruction("pick up the box")
        assert calls == ["score"] and page.session.result.instruction == "pick up the box"
        page.close()
        fresh.close()
    finally:
        app.stop()


def test_the_page_says_which_typos_it_mended(server, scorer):
    from core_model.data.spelling import SpellingFix
    words = {"grab": 50, "the": 50, "red": 50, "bottle": 50}
    mending = Scorer(scorer.model, scorer.tokenizer,
                     spelling=SpellingFix(words, scorer.tokenizer.whole_words()))
    page = make_page(server, mending)
    page.set_instruction("grab the red botle")
    shown = page.instruction.pieces.content
    assert "tdu-mended" in shown and "<s>botle</s> &rarr; <b>bottle</b>" in shown
    assert page.session.result.instruction == "grab the red botle"
    page.set_instruction("grab the red bottle")
    assert "tdu-mended" not in page.instruction.pieces.content
    page.close()


def test_while_typing_the_figures_wait_for_a_pause_and_show_the_last_instruction(
        server, scorer, monkeypatch):
    import time

    from viewer import app
    monkeypatch.setattr(app, "TYPED_FIGURES_AFTER_S", 0.4)
    page = make_page(server, scorer)
    page._figures_due()
    drawn = []
    monkeypatch.setattr(page.attention, "show", lambda result, *a: drawn.append(result))
    for text in ("grab the red can", "pick up the box"):
        page._queue_instruction(text)       # what the debounce calls, no scoring queue here
        assert page.session.instruction == text and not drawn    # rows now, figures later
        time.sleep(0.1)
    time.sleep(0.8)
    assert [r.instruction for r in drawn] == ["pick up the box"]   # once, for the last one
    page.close()


def test_a_new_tabs_first_rows_go_out_before_the_rest_of_its_page(server, scorer, monkeypatch):
    """Sent with the rest, the browser laid out every panel before painting a row: the rows,
    the status and the picture are flushed first, and only later are the other panels built."""
    import time

    from viewer import app
    events = []
    side_panel = app.attention_side_panel
    monkeypatch.setattr(app, "attention_side_panel",
                        lambda *a, **k: (events.append(("panels", time.monotonic())),
                                         side_panel(*a, **k))[1])
    page = InteractivePage(server.gui, server.scene, scorer,
                           StartScene(small_scene(), "test scene", ["grab the red can"]),
                           flush=lambda: events.append(("flush", time.monotonic())),
                           rest_after=0.3)
    names = [e for e, _ in events]
    panels = names.index("panels")
    assert panels >= 1 and set(names[:panels]) == {"flush"}     # rows, then the picture
    assert events[panels][1] - events[panels - 1][1] >= 0.3
    assert len(page.table.rows) == len(small_scene())     # then the page is whole
    assert page.whatif is not None and page.edit_panel is not None
    page.close()


def test_the_picture_is_sent_again_only_when_a_pixel_changed(server):
    """A redraw that changes no box (the page's build redraws what its first rows showed)
    would cost the browser a JPEG decode and a texture upload for nothing."""
    from viewer.views import ImageView
    view = ImageView(server.scene, lambda x, y: None)
    canvas = np.zeros((40, 60, 3), np.uint8)
    view.show(canvas)
    sent = []

    class Handle:           # stands for viser's handle: records what would go to the browser
        image = property(lambda self: None, lambda self, value: sent.append(value.copy()))

    view.handle = Handle()
    view.show(canvas.copy())
    assert sent == []
    changed = canvas.copy()
    changed[5, 5] = 255
    view.show(changed)
    assert len(sent) == 1 and sent[0][5, 5].tolist() == [255, 255, 255]
    view.show(changed.copy())
    assert len(sent) == 1


def test_a_tab_that_closes_while_its_page_is_built_leaves_no_page(monkeypatch):
    """viser reports the tab's disconnect while its page is still being built (the pause
    before the rest of the page): the page is closed once built, and not kept."""
    import threading
    import time
    import types

    from viewer.app import PageApp
    building, closed = threading.Event(), []

    class SlowPage:
        def __init__(self, client):
            building.set()
            time.sleep(0.3)

        def close(self):
            closed.append(self)

    pages = PageApp(SlowPage, "127.0.0.1", free_port())
    try:
        client = types.SimpleNamespace(client_id=7)
        connect = threading.Thread(target=pages._connect, args=(client,))
        connect.start()
        assert building.wait(5)
        pages._disconnect(client)          # before the page exists
        connect.join()
        assert pages.pages == {} and len(closed) == 1
        pages._connect(types.SimpleNamespace(client_id=8))
        assert list(pages.pages) == [8] and len(closed) == 1
    finally:
        pages.stop()


def test_the_ranking_is_sent_before_the_picture_and_the_figures(server, scorer):
    """The browser takes longest over the picture's texture and the figures: the rows and the
    status go out first, in a message flush of their own."""
    events = []
    page = InteractivePage(server.gui, server.scene, scorer,
                           StartScene(small_scene(), "test scene", ["grab the red can"]),
                           flush=lambda: events.append("flush"))
    for name, part in (("table", page.table), ("picture", page.image),
                       ("figures", page.attention)):
        original = part.show
        part.show = lambda *a, _name=name, _show=original, **k: (events.append(_name),
                                                                 _show(*a, **k))
    events.clear()
    page.set_instruction("pick up the box")
    assert events == ["table", "flush", "picture", "flush", "figures"]
    page.close()
