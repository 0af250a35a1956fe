"""Only the user's own page drives the viewer (real sockets); scoring is fair and latest-wins."""

import socket
import threading
import time

import pytest
import viser
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from core_model import InstructionTokenizer, Scorer
from viewer.access import ConnectionGuard
from viewer.app import StartScene, ViewerApp
from viewer.scheduler import ScoringQueue

from .test_viewer import make_page, small_scene, spread_demo_model


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def scorer() -> Scorer:
    return Scorer(spread_demo_model(), InstructionTokenizer())


@pytest.fixture()
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def app(scorer):
    app = ViewerApp(scorer, StartScene(small_scene(), "s", ["grab the red can"]),
                    port=free_port())
    yield app
    app.stop()


def first_message(app: ViewerApp, path: str, origin: str | None):
    """What the server sends first to a WebSocket client of this path and Origin, or the
    close code when it refuses the connection."""
    url = f"ws://127.0.0.1:{app.guard.port}{path}"
    with connect(url, origin=origin, subprotocols=[f"viser-v{viser.__version__}"],
                 open_timeout=20) as ws:
        try:
            return ws.recv(timeout=20)
        except ConnectionClosed as closed:
            return closed.rcvd.code if closed.rcvd else None


def test_the_printed_url_carries_the_token_the_socket_needs(app):
    assert f"/?token={app.guard.token}" in app.url
    assert app.url.startswith(f"http://127.0.0.1:{app.guard.port}/?websocket=ws://")


def test_a_client_with_token_and_own_origin_is_served(app):
    message = first_message(app, f"/?token={app.guard.token}",
                            f"http://127.0.0.1:{app.guard.port}")
    assert isinstance(message, bytes) and message


@pytest.mark.parametrize("path, origin", [
    ("/", "own"),                                    # no token
    ("/?token=guess", "own"),                        # wrong token
    ("/?token=TOKEN", "http://evil.example.com"),    # a page on another site
    ("/?token=TOKEN", "http://127.0.0.1:1"),         # a page served from another local port
])
def test_a_client_without_the_token_or_from_another_origin_is_refused(app, path, origin):
    origin = f"http://127.0.0.1:{app.guard.port}" if origin == "own" else origin
    before = len(app.pages)
    assert first_message(app, path.replace("TOKEN", app.guard.token), origin) == 1008
    time.sleep(0.5)
    assert len(app.pages) == before                  # no page was built for it


def test_origin_rules():
    guard = ConnectionGuard("127.0.0.1", 8080, "tok")
    ok = {"Host": "127.0.0.1:8080"}
    assert guard.refusal("/?token=tok", {**ok, "Origin": "http://localhost:8080"}) is None
    assert guard.refusal("/?token=tok", ok) is None          # not a browser: the token decides
    assert "origin" in guard.refusal("/?token=tok", {**ok, "Origin": "http://127.0.0.1:8081"})
    assert "origin" in guard.refusal("/?token=tok", {**ok, "Origin": "null"})
    assert "token" in guard.refusal("/?token=tox", ok)
    everywhere = ConnectionGuard("0.0.0.0", 8080, "tok")
    lan = {"Host": "10.1.2.3:8080", "Origin": "http://10.1.2.3:8080"}
    assert everywhere.refusal("/?token=tok", lan) is None
    assert everywhere.refusal("/?token=tok", {**lan, "Host": "evil.example.com:8080"})
    assert ConnectionGuard("127.0.0.1", 8080, None).refusal("/", ok) is None


def test_a_tabs_newer_job_replaces_its_queued_one_and_keeps_its_place():
    queue = ScoringQueue(workers=1)
    ran, gate = [], threading.Event()
    queue.submit("a", gate.wait)                     # keeps the only worker busy
    time.sleep(0.1)
    for job in ("b1", "c1", "b2", "b3", "c2"):
        queue.submit(job[0], lambda job=job: ran.append(job))
    gate.set()
    deadline = time.time() + 5
    while len(ran) < 2 and time.time() < deadline:
        time.sleep(0.01)
    queue.stop()
    assert ran == ["b3", "c2"]   # b's last text first (b queued before c), half-typed ones never


def test_a_busy_tab_does_not_hold_back_the_others():
    queue = ScoringQueue(workers=2)
    ran, gate = [], threading.Event()
    queue.submit("a", gate.wait)
    time.sleep(0.1)
    queue.submit("a", lambda: ran.append("a2"))      # waits for a's running job
    queue.submit("b", lambda: ran.append("b"))
    deadline = time.time() + 5
    while not ran and time.time() < deadline:
        time.sleep(0.01)
    assert ran == ["b"]
    gate.set()
    while len(ran) < 2 and time.time() < deadline:
        time.sleep(0.01)
    queue.stop()
    assert ran == ["b", "a2"]


def test_typing_fast_shows_only_the_last_instructions_ranking(server, scorer):
    queue = ScoringQueue(workers=1)
    page = make_page(server, scorer)
    page.scoring = queue
    rescore = page.session.rescore
    # a slow model
    page.session.rescore = lambda text, known=None: (time.sleep(0.5), rescore(text, known))[1]
    shown = []
    redraw = page.redraw
    page.redraw = lambda *a, **k: (shown.append((time.perf_counter(), page.session.instruction)),
                                   redraw(*a, **k))
    texts = ["grab the", "grab the red", "grab the red can on the left"]
    for text in texts:
        typed_last = time.perf_counter()
        page._typed(text)
        time.sleep(0.2)                              # past the debounce: each one is queued
    deadline = time.time() + 20
    while (not shown or shown[-1][1] != texts[-1]) and time.time() < deadline:
        time.sleep(0.02)
    time.sleep(0.5)
    queue.stop()
    assert [text for t, text in shown if t > typed_last] == [texts[-1]]
    assert page.session.result.instruction == texts[-1]


def test_an_instruction_with_nothing_to_read_is_shown_as_refused(server, scorer):
    page = make_page(server, scorer)
    page.set_instruction("?!.,;:-...!!!")
    assert "nothing to read" in page.instruction.pieces.content
    assert page.session.result is None                # no ranking drawn for it
    page.set_instruction("grab the red can")
    assert page.session.result is not None and "nothing" not in page.instruction.pieces.content


def test_a_taken_port_creates_no_label_store(tmp_path, capsys):
    from viewer.cli import main
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        labels = tmp_path / "labels.sqlite"
        assert main(["--data", str(tmp_path), "--failures", "--labels", str(labels),
                     "--port", str(port)]) == 2
    assert f"port {port}" in capsys.readouterr().err and not labels.exists()
