"""The viser app: a server whose every browser tab gets its own interactive page.

Interactive mode: one scene (from the command line, or uploaded into a tab), an instruction box
that rescores as the user types, boxes coloured by p(target), the attention panel with its
"Explain by" methods (viewer/explain_views.py), a "What if" folder (viewer/whatif_panel.py) and
an editable candidate set (viewer/edit_panel.py).
PageApp is the server either mode runs on (dataset mode's page is in dataset_mode.py).
"""

from __future__ import annotations

import dataclasses
import socket
import threading
import time
from collections.abc import Callable
from typing import Protocol

import viser
import viser._messages

from core_model import PreparedScene, Scene, Scorer, ScoreResult
from core_model.data.boxes import BoxError
from core_model.data.scene import SceneError, decode_image
from core_model.model.tokenizer import TokenizerError
from core_model.runtime.threads import idle_cores

from .access import ConnectionGuard, new_token
from .edit_panel import Edit, EditPanel
from .edits import CandidateEdits, EditError
from .explain_views import ExplainSession
from .regions import DEFAULT_EXAMPLES, propose_regions
from .scheduler import ScoringQueue
from .state import SAME_OBJECT_IOU, nothing_above
from .views import (
    CandidateTable,
    InstructionBox,
    attention_side_panel,
    controls_column,
    esc,
    text_html,
)
from .whatif import WhatIf, drop_box, hide_word, other_instruction
from .whatif_panel import WhatIfPanel

DEBOUNCE_S = 0.08              # viser sends every keystroke; score once typing pauses
# A new tab's first rows and its picture go out alone, and the rest of its page (attention
# panel, What if, Image, Edit boxes) this much later: sent together, the browser built and laid
# out all of it before it painted a row, and at 0.4 s it still came too soon on a busy machine
# (docs/benchmarks.md, "The rest of the page after the rows").
REST_OF_PAGE_AFTER_S = 0.8
# The attention figures trail the rows they belong to: viser sends plotly.js (3.5 MB) with a
# tab's first figure, and a browser that parses it, or redraws a heatmap, before painting
# showed the rows late (bench/bench_first_load.py, docs/benchmarks.md). A new tab's come this
# long after the rest of its page (1.5 s after its rows). While the user types, each ranking
# goes out at once and the figures only once typing has paused for TYPED_FIGURES_AFTER_S.
FIRST_FIGURES_AFTER_S = 0.7
TYPED_FIGURES_AFTER_S = 0.3
MAX_UPLOAD_BYTES = 20_000_000
MAX_UPLOAD_PIXELS = 25_000_000


class PortTaken(RuntimeError):
    pass


@dataclasses.dataclass
class StartScene:
    scene: Scene
    name: str
    examples: list[str]
    # made once for every tab (ViewerApp), so a new tab's first rows wait for no model
    prepared: PreparedScene | None = None
    first: ScoreResult | None = None      # the first example, scored


class Debouncer:
    """Call `fn(value)` once no new value arrived for `delay` seconds."""

    def __init__(self, delay: float, fn: Callable[[str], None]):
        self.delay, self.fn = delay, fn
        self.timer: threading.Timer | None = None
        self.lock = threading.Lock()

    def __call__(self, value: str) -> None:
        with self.lock:
            if self.timer is not None:
                self.timer.cancel()
            self.timer = threading.Timer(self.delay, self.fn, (value,))
            self.timer.daemon = True
            self.timer.start()

    def cancel(self) -> None:
        with self.lock:
            if self.timer is not None:
                self.timer.cancel()


def image_from_upload(name: str, data: bytes):
    """An uploaded file as an RGB image, or SceneError saying why not."""
    if len(data) > MAX_UPLOAD_BYTES:
        raise SceneError(f"{name} is {len(data) / 1e6:.1f} MB; uploads are limited to "
                         f"{MAX_UPLOAD_BYTES / 1e6:.0f} MB")
    return decode_image(data, name=name, max_pixels=MAX_UPLOAD_PIXELS)


class InteractivePage:
    """One tab: the pieces from views.py wired to a Session. All changes go through `lock`, so
    callbacks from viser's thread pool and the debounce timer never interleave."""

    def __init__(self, gui: viser.GuiApi, scene_api: viser.SceneApi, scorer: Scorer,
                 start: StartScene, scoring: ScoringQueue | None = None,
                 notify: Callable[[str, str], None] = lambda title, body: None,
                 camera: viser.CameraHandle | None = None,
                 download: Callable[[str, bytes], None] | None = None,
                 flush: Callable[[], None] = lambda: None, rest_after: float = 0.0):
        """`flush`: send what is queued for the tab now (viser batches messages).
        `rest_after`: seconds between the first rows' flush and the rest of the page; the
        page's lock is held meanwhile, so a click or a key waits for the whole page."""
        self.lock = threading.RLock()
        with self.lock:
            self.flush = flush
            self.camera = camera
            self.scoring = scoring          # None: score on the debounce timer's thread
            self.typed = 0          # instructions typed so far: a newer one makes older stale
            self.session = ExplainSession(scorer)
            self.notify = notify
            self.session.load(start.scene, start.name, start.examples, prepared=start.prepared)
            self.last_ms: float | None = None

            self.image = controls_column(gui, scene_api, self._clicked, controls_width=380)
            self.status = gui.add_html("")
            self.debounce = Debouncer(DEBOUNCE_S, self._queue_instruction)
            with gui.add_folder("Instruction"):
                self.instruction = InstructionBox(gui, start.examples, self._typed)
            with gui.add_folder("Boxes"):
                self.threshold = gui.add_slider("Threshold", 0.0, 1.0, 0.01,
                                                self.session.options.threshold)
                self.hide = gui.add_checkbox("Hide below threshold", False)
                # no hint: its tooltip would stay over the slider above after a click
                self.per_object = gui.add_checkbox("One box per object", False)
                gui.add_html(text_html(f'<span style="color:#666">one object: proposals '
                                       f'overlapping by IoU &ge; {SAME_OBJECT_IOU:g}, shown as '
                                       f'its best box (+n)</span>'))
                for control in (self.threshold, self.hide, self.per_object):
                    control.on_update(lambda _: self._options_changed())
            self.table = CandidateTable(gui, self.pick)
            self._first_rows(start)
            time.sleep(rest_after)
            self.attention = attention_side_panel(gui, scorer.config, self.session.options,
                                                  self._attention_changed, explain_by=True)
            self.whatif = WhatIfPanel(gui, self.what_if)
            with gui.add_folder("Image"):
                self.upload = gui.add_upload_button("Upload image", mime_type="image/*",
                                                    hint=f"PNG, JPEG, BMP, WebP or TIFF, up to "
                                                    f"{MAX_UPLOAD_BYTES // 1_000_000} MB and "
                                                    f"{MAX_UPLOAD_PIXELS // 1_000_000} MP; "
                                                    f"regions are proposed anew")
                self.upload_status = gui.add_html("")
                self.upload.on_upload(lambda _: self.load_upload(self.upload.value.name,
                                                                 self.upload.value.content))
            self.edit_panel = EditPanel(gui, scene_api, self.image, self.apply_edit,
                                        lambda: self.session.selected,
                                        lambda: self.session.loaded.display, download)
            self.edit_panel.reset(CandidateEdits.of(start.scene), start.examples)
            self.figures_shown, self.figure_timer = False, None
            self.set_instruction(self.instruction.text.value, figures_after=FIRST_FIGURES_AFTER_S,
                                 known=start.first)
            if camera is not None:
                self._fit_camera()
                camera.on_update(self._camera_moved)

    def _first_rows(self, start: StartScene) -> None:
        """The start instruction's ranking and the status, flushed, then the picture, before
        the rest of the page exists (the full redraw after it finds both unchanged)."""
        s = self.session
        try:
            s.rescore(self.instruction.text.value, start.first)
        except TokenizerError:
            return                  # the full redraw says why
        self.table.show(s.result, len(s.loaded.scene), s.selected, groups=s.groups())
        self._show_status()
        self.flush()
        self.image.show(s.canvas())
        self.flush()

    # --- events (each takes the lock, updates the session, redraws what changed) ---
    def _typed(self, text: str) -> None:
        self.typed += 1
        self.debounce(text)

    def _queue_instruction(self, text: str) -> None:
        version = self.typed
        if self.scoring is None:
            self.set_instruction(text, version, figures_after=TYPED_FIGURES_AFTER_S)
        else:
            self.scoring.submit(id(self), lambda: self.set_instruction(
                text, version, figures_after=TYPED_FIGURES_AFTER_S))

    def set_instruction(self, text: str, version: int | None = None,
                        figures_after: float | None = None,
                        known: ScoreResult | None = None) -> None:
        """Score `text` and redraw; a result whose instruction was retyped meanwhile (`version`
        older than `typed`) is dropped, so the page never shows a stale ranking.
        `figures_after`: the attention figures that many seconds later, unless a newer redraw
        draws them first (None: at once). `known`: this scene's result for `text`, scored
        before (the status then gives no scoring time)."""
        with self.lock:
            reused = known is not None and known.instruction == text
            t0 = None if reused else time.perf_counter()
            try:
                result = self.session.rescore(text, known if reused else None)
                if version is not None and version != self.typed:
                    return
                self.attention.set_words(result.encoding)
                self.whatif.set_words(result.encoding)
                self.instruction.show(result.encoding)
            except TokenizerError as exc:
                self.attention.set_words(None)
                self.whatif.set_words(None)
                self.instruction.show(None, error=str(exc))
            self.redraw(attention=figures_after is None, started=t0)
            if figures_after is not None:
                self._figures_after(figures_after)

    def _figures_after(self, delay: float) -> None:
        self.figures_shown = False
        if self.figure_timer is not None:
            self.figure_timer.cancel()
        self.figure_timer = threading.Timer(delay, self._figures_due)
        self.figure_timer.daemon = True
        self.figure_timer.start()

    def _figures_due(self) -> None:
        with self.lock:
            if not self.figures_shown:
                self._show_attention()

    def pick(self, k: int | None) -> None:
        with self.lock:
            self.session.pick(k)
            self.redraw()

    def _clicked(self, x: float, y: float) -> None:
        with self.lock:
            if self.session.pick_at(x, y) is not None:
                self.redraw()

    def _options_changed(self) -> None:
        with self.lock:
            self.session.options.threshold = float(self.threshold.value)
            self.session.options.hide_below = bool(self.hide.value)
            self.session.options.per_object = bool(self.per_object.value)
            self.redraw(attention=False)    # the panel shows the same candidate as before

    def _attention_changed(self) -> None:
        with self.lock:
            self.redraw()

    def what_if(self, kind: str, value: object = None) -> WhatIf | None:
        """Score one edit of the input ("word": hide word `value` as the folder's mode says,
        "box": drop the selected box, "text": instruction `value` instead) and show every
        candidate's new p; a bad one only earns a message."""
        with self.lock:
            s = self.session
            if s.result is None:
                self.whatif.say("No scores yet: type an instruction.")
                return None
            try:
                with s.scoring_lock:
                    if kind == "word":
                        result = hide_word(s.scorer, s.loaded.prepared, s.result, int(value),
                                           self.whatif.mode.value)
                    elif kind == "box":
                        result = drop_box(s.scorer, s.loaded.prepared, s.result, s.selected)
                    elif kind == "text":
                        result = other_instruction(s.scorer, s.loaded.prepared, s.result,
                                                   str(value))
                    else:
                        raise ValueError(f"what if: 'word', 'box' or 'text', not {kind!r}")
            except (TokenizerError, IndexError, ValueError) as exc:
                self.whatif.say(f"Not scored: {exc}")
                return None
            self.whatif.show(result)
            return result

    def apply_edit(self, change: Edit, what: str) -> bool:
        """Edit the candidate set, rescan the scene with it and rescore (a drawn box becomes
        the selection); a refused edit changes nothing and says why."""
        with self.lock:
            edits, ld = self.edit_panel.edits, self.session.loaded
            before = (edits.boxes, edits.features, edits.drawn)
            try:
                k = change(edits)
                self.session.load(edits.scene(), ld.name, ld.examples)
            except (EditError, SceneError, BoxError) as exc:
                edits.boxes, edits.features, edits.drawn = before
                self.edit_panel.say(f"Not changed: {exc}", error=True)
                return False
            if k is not None:
                self.session.pick(k)
            self.set_instruction(self.session.instruction)   # the one the page shows
            state = "edited" if edits.edited else "as proposed"
            self.edit_panel.say(f"{what}; {len(edits.boxes)} boxes ({state}).")
            return True

    def load_upload(self, name: str, data: bytes) -> bool:
        """Replace this tab's scene by an uploaded image; a bad file only earns a message."""
        with self.lock:
            try:
                image = image_from_upload(name, data)
                scene = Scene(boxes=propose_regions(image), image=image)
                self.session.load(scene, name, DEFAULT_EXAMPLES)
            except (SceneError, BoxError) as exc:
                self.upload_status.content = text_html(f"<b>Upload refused:</b> {esc(exc)}")
                self.notify("Upload refused", str(exc))
                return False
            self.instruction.set_examples(DEFAULT_EXAMPLES)
            self.edit_panel.reset(CandidateEdits.of(scene), DEFAULT_EXAMPLES)
            self.upload_status.content = text_html(
                f"Showing <b>{esc(name)}</b> ({image.shape[1]} x {image.shape[0]}), "
                f"{len(self.session.loaded.scene)} proposed regions.")
            self.set_instruction(self.instruction.text.value)
            self._fit_camera()
            return True

    def close(self) -> None:
        """The tab went away: drop a pending rescore."""
        self.debounce.cancel()
        if self.figure_timer is not None:
            self.figure_timer.cancel()
        if self.scoring is not None:
            self.scoring.cancel(id(self))

    # --- drawing ---
    def _fit_camera(self) -> None:
        if self.camera is not None:
            self.fitted_aspect = float(self.camera.aspect)
            self.image.fit_camera(self.camera)

    def _camera_moved(self, camera: viser.CameraHandle) -> None:
        """Refit when the canvas changes shape (window resized, panels docked), not when the
        user pans or zooms."""
        if abs(float(camera.aspect) - self.fitted_aspect) > 0.02:
            with self.lock:
                self._fit_camera()

    def redraw(self, attention: bool = True, started: float | None = None) -> None:
        """Ranking and status first, sent at once, then the picture, then the attention panel:
        the browser takes about 0.2 s to decode the picture's JPEG and upload it as a texture
        (software WebGL here), and more for the figures, and the ranking is what the user waits
        for (docs/benchmarks.md). `started`: when the scoring began (the status says how long
        the ranking took)."""
        s = self.session
        self.table.show(s.result, len(s.loaded.scene), s.selected, groups=s.groups())
        if started is not None:
            self.last_ms = 1000 * (time.perf_counter() - started)
        self._show_status()
        self.flush()
        self.image.show(s.canvas())
        if attention:
            self.flush()
            self._show_attention()

    def _show_attention(self) -> None:
        s = self.session
        self.attention.show(s.result, s.selected, s.explained())
        self.figures_shown = True

    def _show_status(self) -> None:
        s, ld = self.session, self.session.loaded
        line = f"<b>{esc(ld.name)}</b>: {len(ld.scene)} regions"
        if s.result is not None:
            best = s.result.best
            none = nothing_above(s.result, s.options.threshold)
            line += (f'; <b class="tdu-none">{esc(none)}</b>' if none
                     else f"; best <b>region {best}</b> p={s.result.probs[best]:.4f}")
            if s.selected != best:
                line += (f"; selected <b>region {s.selected}</b> "
                         f"p={s.result.probs[s.selected]:.4f}")
        if self.last_ms is not None:
            line += (f'<br><i>"<span class="tdu-scored">{esc(s.instruction)}</span>" scored and '
                     f'ranked in {self.last_ms:.0f} ms</i>')
        self.status.content = text_html(line)


class Page(Protocol):
    def close(self) -> None: ...


def check_port_free(host: str, port: int) -> None:
    """PortTaken now, before the command creates anything (a label store) for a server that
    cannot start."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise PortTaken(f"port {port} on {host} is in use ({exc.strerror}); pass another "
                            f"--port") from exc


def open_server(host: str, port: int, guard: ConnectionGuard) -> viser.ViserServer:
    """viser on exactly `port` (PortTaken otherwise), serving only connections `guard` lets
    through, with the share tunnel switched off and the scene set up for an image whose rows
    run down the screen."""
    server = viser.ViserServer(host=host, port=port, label="tdu-viewer", verbose=False)
    if server.get_port() != port:
        actual = server.get_port()
        server.stop()
        raise PortTaken(f"port {port} is in use (viser would have moved to {actual}); pass "
                        f"another --port")
    guard.attach(server)
    # Any tab could otherwise ask viser to open a public tunnel through share.viser.studio.
    server._websock_server.unregister_handler(viser._messages.ShareUrlRequest)
    server.scene.set_up_direction("-y")
    server.gui.configure_theme(control_width="large", show_share_button=False, show_logo=False)
    return server


class PageApp:
    """A server on which every connecting tab gets its own page, built on `client.gui` and
    `client.scene` by `make_page`, so two people never see each other's state."""

    def __init__(self, make_page: Callable[[viser.ClientHandle], Page], host: str, port: int,
                 require_token: bool = True):
        self.make_page = make_page
        self.pages: dict[int, Page] = {}
        self.left_early: set[int] = set()     # tabs that closed while their page was built
        self.pages_lock = threading.Lock()
        self.guard = ConnectionGuard(host, port, new_token() if require_token else None)
        self.server = open_server(host, port, self.guard)
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)

    @property
    def url(self) -> str:
        """The page's address, with the token that opens its WebSocket."""
        return self.guard.page_url()

    def _connect(self, client: viser.ClientHandle) -> None:
        page = self.make_page(client)
        with self.pages_lock:
            left = client.client_id in self.left_early
            if left:
                self.left_early.discard(client.client_id)
            else:
                self.pages[client.client_id] = page
        if left:
            page.close()

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self.pages_lock:
            page = self.pages.pop(client.client_id, None)
            if page is None:
                self.left_early.add(client.client_id)
        if page is not None:
            page.close()

    def stop(self) -> None:
        self.server.stop()


def red_notice(client: viser.ClientHandle) -> Callable[[str, str], None]:
    return lambda title, body: client.add_notification(title, body, color="red",
                                                       auto_close_seconds=8)


class ViewerApp(PageApp):
    """Interactive mode: every tab starts on the command line's scene."""

    def __init__(self, scorer: Scorer, start: StartScene, host: str = "127.0.0.1",
                 port: int = 8080, require_token: bool = True, workers: int | None = None):
        self.scorer = scorer
        prepared = scorer.prepare(start.scene)   # a scene this model cannot read fails now
        first = scorer.score(prepared, start.examples[0]) if start.examples else None
        self.start_scene = dataclasses.replace(start, prepared=prepared, first=first)
        # one worker per idle core, each forward on one torch thread (viewer/cli.py)
        self.scoring = ScoringQueue(workers or idle_cores())
        try:
            super().__init__(self._page, host, port, require_token)
        except BaseException:
            self.scoring.stop()
            raise

    def _page(self, client: viser.ClientHandle) -> InteractivePage:
        return InteractivePage(client.gui, client.scene, self.scorer, self.start_scene,
                               self.scoring, notify=red_notice(client), camera=client.camera,
                               download=client.send_file_download, flush=client.flush,
                               rest_after=REST_OF_PAGE_AFTER_S)

    def stop(self) -> None:
        super().stop()
        self.scoring.stop()
