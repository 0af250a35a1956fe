"""Dataset mode: step through a split's predictions, and label the failures.

Each tab has its own Browser (cell, order, position), its own Session (the shown sample's scene
scored with its instruction, for the boxes and the attention panel) and, when labelling, its own
Labeller (pending choice per sample). Every event takes the page's lock; scoring also takes the
app's scoring lock, so one forward pass runs at a time.

Keys (viser commands with hotkeys; they also appear in the command palette, Ctrl/Cmd+K): N next,
P previous, and when labelling 1-5 the categories in Table III's order and Enter to save.
The "Calibration" folder shows the split's reliability diagram (the p of its predictions as the
file carries them) and a dropdown of its filled bins: a viser GUI image has no click event, so
picking a bin there is how "a click on a bin" filters the samples; it combines (AND) with the
"Show" cell and the "Kind" of instruction, and a combination that holds no sample is refused
with the old filters kept. The "Filters" folder (closed at first) adds the scene's top-1
outcome, a failure's first suggested category, the saved label (labelling page) and a p range
to that AND; the top-1 and suggestion filters and the margin order read the app's SceneIndex,
which scores every scene once in the background (the Samples folder says how far it is): a view
made part-way holds the scenes scored so far and is redone when the index is done. The "Grid"
box shows the view's samples as tiles, a page at a time (N/P and the step buttons move pages);
a click on a tile opens its sample. The "Scene ranking" folder lists every region of the scene
by p; a click on a row selects that region as a click on its box does (the attention panel
follows it, the blue box stays). viser
ignores hotkeys while a text field has focus (typing a note never steps), so after typing a
note press Tab (to the Save button) or click outside the field before using them.
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Callable

import numpy as np
import viser

from core_model.scoring.calibration import reliability
from core_model.scoring.evaluate import confusion
from core_model.scoring.predictions import Top1
from drawing.reliability import reliability_diagram
from recordings.labels import LabelStore, LabelStoreError
from recordings.suggest import CATEGORIES, DESCRIPTIONS

from .app import PageApp, red_notice
from .browse import (
    ANY,
    CELLS,
    FAILURE_CELLS,
    LABELS,
    SUGGESTED,
    TOP1,
    BrowseError,
    Browser,
    bin_labels,
    in_cell,
)
from .grid import GridLayout, ImageCache, grid_canvas
from .labelling import Labeller
from .samples import DataSource, SampleView
from .scene_index import SceneIndex
from .state import Session
from .views import CandidateTable, error_html, esc, page_frame, pieces_html, text_html

STEP, PREVIOUS, NEXT = "Step", "Previous (P)", "Next (N)"


def command(gui: viser.GuiApi, label: str, hotkey: str, fn: Callable[[], object]) -> None:
    """A command-palette entry with a hotkey (viser's only keyboard events)."""
    gui.add_command(label, hotkey=hotkey).on_trigger(lambda _: fn())


def top1_html(t: Top1) -> str:
    """The scene's top-1 outcome: is its best box the target (IoU >= 0.5 with its box)?"""
    word = "right" if t.correct else "wrong"
    if len(t.best) == 1:
        how = f"best r{t.best[0]}, IoU {t.iou[0]:.2f} with the target"
    else:
        how = (" and ".join(f"r{k}" for k in t.best) + " tie at the top, IoU "
               + " and ".join(f"{v:.2f}" for v in t.iou) + " with the target")
    return f'top-1: <b class="tdu-top1">{word}</b> ({how}; p={t.p:.4f})'


def mismatch_html(p: float) -> str:
    """Said when the page's p for the candidate is not the predictions file's."""
    return (f'<span style="color:#b00">this page scores p={p:.4f}: were the predictions made '
            f'by another checkpoint?</span>')


def ringed_html(selected: int, candidate: int) -> str:
    """Whose attention is shown, when a click chose another region than the candidate."""
    if selected == candidate:
        return ""
    return f"<br>attention of <b>region {selected}</b> (ringed); step to reset"


def cell_label(browser: Browser, cell: str) -> str:
    name = "failures (FP + FN)" if cell == "failures" else cell
    return f"{name}: {browser.count(cell)}"


class DatasetPage:
    """One tab of dataset mode (with `labeller`: the failure labelling page; with `index`, the
    app's SceneIndex: the top-1, suggestion and margin filters and sort)."""

    grid_on = False                 # the picture shows the view's tiles instead of a sample
    layout = GridLayout()
    index: SceneIndex | None = None

    def __init__(self, gui: viser.GuiApi, scene_api: viser.SceneApi, source: DataSource,
                 scoring_lock: threading.Lock, *, failures: bool = False,
                 labeller: Labeller | None = None, index: SceneIndex | None = None,
                 notify: Callable[[str, str], None] = lambda title, body: None,
                 camera: viser.CameraHandle | None = None):
        self.lock = threading.RLock()
        self.source, self.labeller, self.notify, self.camera = source, labeller, notify, camera
        self.index = index
        label_of = (None if labeller is None else
                    lambda r: getattr(labeller.store.get(source.key(r)), "category", None))
        self.browser = Browser(source.predictions, FAILURE_CELLS if failures else CELLS,
                               index=index, label_of=label_of)
        self.view = SampleView(source, Session(source.scorer, scoring_lock))
        self.images = ImageCache(source.image)
        self.quiet = False      # set while the server itself changes a dropdown

        self.image, self.attention = page_frame(gui, scene_api, source.scorer.config,
                                                self.view.session.options, self._clicked,
                                                self._attention_changed, controls_width=400)
        self.summary = gui.add_html(self._summary_html())
        self.status = gui.add_html("")
        self._sample_controls(gui, "Order", "an id from the predictions file")
        self._filter_controls(gui)
        self._calibration_controls(gui)
        with gui.add_folder("Instruction"):
            self.instruction = gui.add_html("")
        command(gui, "Next sample", "N", lambda: self.step(1))
        command(gui, "Previous sample", "P", lambda: self.step(-1))
        if labeller is not None:
            self.failure_keys = [source.key(r) for r in source.predictions
                                 if in_cell(r, "failures")]
            with gui.add_folder("Label"):
                self._label_controls(gui)
        self.table = CandidateTable(gui, self.pick, title="Scene ranking")
        with self.table.folder:
            self.named = gui.add_html("")
        self._start()

    def _start(self) -> None:
        """Follow the index, draw the first sample, fit the camera and keep it fitted."""
        if self.index is not None:
            self.index.listen(self._index_moved)
            self._index_moved()
        self.show()
        if self.camera is not None:
            self._fit_camera()
            self.camera.on_update(self._camera_moved)

    def _sample_controls(self, gui: viser.GuiApi, order: str, id_hint: str) -> None:
        """The Samples folder: cell, kind, order, step, grid, go to id."""
        with gui.add_folder("Samples"):
            self.labels_of = {cell_label(self.browser, c): c for c in self.browser.cells}
            self.cell = gui.add_dropdown("Show", list(self.labels_of))
            self.kind = gui.add_dropdown("Kind", [ANY, *self.browser.kinds],
                                         hint="instruction kind, as the accuracy by kind "
                                              "groups them")
            self.order = gui.add_dropdown(order, self.browser.sorts)
            self.step_buttons = gui.add_button_group(STEP, (PREVIOUS, NEXT))
            self.grid = gui.add_checkbox("Grid", False, hint="tiles of this view's samples, a "
                                         "page at a time (N/P move pages); a click on a tile "
                                         "opens it")
            self.goto = gui.add_text("Sample id", "", hint=id_hint)
            self.go = gui.add_button("Go to id")
            self.nav = gui.add_html("")
            self.index_line = gui.add_html("")
        self.grid.on_update(lambda _: self._quietly(self.set_grid, self.grid.value))
        self.cell.on_update(lambda _: self._quietly(self.set_cell,
                                                    self.labels_of[self.cell.value]))
        self.order.on_update(lambda _: self._quietly(self.set_sort, self.order.value))
        self.kind.on_update(lambda _: self._quietly(self.set_kind, self.kind.value))
        self.step_buttons.on_click(lambda e: self.step(-1 if e.target.value == PREVIOUS else 1))
        self.go.on_click(lambda _: self.go_to(self.goto.value))

    def _filter_controls(self, gui: viser.GuiApi) -> None:
        """The Filters folder: top-1 and suggestion (with an index), saved label (when
        labelling), p range."""
        with gui.add_folder("Filters", expand_by_default=False):
            self.top1 = self.suggested_filter = self.label_filter = None
            if self.index is not None:
                self.top1 = gui.add_dropdown("Top-1", list(TOP1),
                                             hint="is the scene's best box the target?")
                self.suggested_filter = gui.add_dropdown(
                    "Suggested", list(SUGGESTED), hint="a failure's first suggested category")
                self.top1.on_update(lambda _: self._quietly(self.set_top1, self.top1.value))
                self.suggested_filter.on_update(lambda _: self._quietly(
                    self.set_category, self.suggested_filter.value))
            if self.labeller is not None:
                self.label_filter = gui.add_dropdown("Saved label", list(LABELS),
                                                     hint="the label store's category")
                self.label_filter.on_update(lambda _: self._quietly(
                    self.set_label, self.label_filter.value))
            self.p_range = gui.add_multi_slider("p range", 0.0, 1.0, 0.01, (0.0, 1.0),
                                                hint="only samples whose p (the file's) is "
                                                     "in this range")
        self.p_range.on_update(lambda _: self._quietly(lambda v: self.set_p_range(*v),
                                                       self.p_range.value))

    def _calibration_controls(self, gui: viser.GuiApi) -> None:
        """The Calibration folder: the reliability diagram of the file's p and its bins."""
        predictions = self.source.predictions
        with gui.add_folder("Calibration", expand_by_default=False):
            rel = reliability(np.array([r.p for r in predictions]),
                              np.array([r.label for r in predictions]))
            self.diagram = gui.add_image(
                reliability_diagram(rel.edges, rel.accuracy, rel.counts, rel.ece,
                                    title=self.source.split),
                label="reliability of the file's p", format="png")
            self.bins_of = bin_labels(rel)
            self.bin = gui.add_dropdown("Confidence bin", list(self.bins_of),
                                        hint="only the samples of one bar of the diagram")
        self.bin.on_update(lambda _: self._quietly(lambda label: self.set_bin(
            self.bins_of[label]), self.bin.value))

    def _label_controls(self, gui: viser.GuiApi) -> None:
        self.suggested = gui.add_html("")
        self.category_buttons = {}
        for i, c in enumerate(CATEGORIES, 1):
            button = gui.add_button(f"{i} · {c}: {DESCRIPTIONS[c]}")
            button.on_click(lambda _, c=c: self.choose(c))
            self.category_buttons[c] = button
            command(gui, f"Label {c} ({DESCRIPTIONS[c]})", str(i), lambda c=c: self.choose(c))
        self.note = gui.add_text("Note", "", hint="free text saved with the label")
        self.note.on_update(lambda _: self.set_note(self.note.value))
        self.save_button = gui.add_button("Save label (Enter)", color="green")
        self.save_button.on_click(lambda _: self.save())
        command(gui, "Save label", "enter", self.save)
        self.label_status = gui.add_html("")
        self.progress_bar = gui.add_progress_bar(0.0, color="green")
        self.progress_text = gui.add_html("")

    # --- events: each takes the lock, changes the state, redraws what changed ---
    def step(self, delta: int) -> None:
        """To the next or previous sample, or with the grid on to the first of the next or
        previous page of tiles."""
        with self.lock:
            b, per = self.browser, self.layout.per_page
            if self.grid_on:
                here = self.layout.page_of(b.pos)
                page = min(max(here + delta, 0), self.layout.page_of(len(b.order) - 1))
                if page != here:
                    b.jump(page * per)
                    self.show()
                    return
            elif b.step(delta):
                self.show()
                return
            self.nav.content = text_html(f"<i>{'first' if delta < 0 else 'last'} "
                                         f"{'page' if self.grid_on else 'sample'} of this "
                                         f"view</i>")

    def set_grid(self, on: bool) -> None:
        """Show the view's samples as tiles (on) or the current sample's picture."""
        with self.lock:
            self.grid_on = bool(on)
            self._sync_filters()
            self._draw()
            if self.camera is not None:
                self._fit_camera()

    def _open_tile(self, x: float, y: float) -> None:
        """A click on the grid: open the sample of the tile under it, back on the picture."""
        b = self.browser
        slot = self.layout.slot_at(x, y)
        pos = None if slot is None else self.layout.page_of(b.pos) * self.layout.per_page + slot
        if pos is None or pos >= len(b.order):
            return
        b.jump(pos)
        self.grid_on = False
        self._sync_filters()
        self.show()
        if self.camera is not None:
            self._fit_camera()

    def go_to(self, sample_id: str) -> bool:
        with self.lock:
            if not self._browse(lambda: self.browser.go_to(sample_id), notice="Not found"):
                return False
            self.show()
            return True

    def set_cell(self, cell: str) -> None:
        with self.lock:
            self._browse(lambda: self.browser.set_cell(cell))
            self._sync_dropdowns()
            self.show()

    def _browse(self, change: Callable[[], object], notice: str | None = None) -> bool:
        """Apply a navigation change; a refused one is said in the nav line (and notified)."""
        try:
            change()
        except BrowseError as exc:
            self.nav.content = error_html(str(exc))
            if notice:
                self.notify(notice, str(exc))
            return False
        return True

    def set_sort(self, sort: str) -> None:
        with self.lock:
            self._browse(lambda: self.browser.set_sort(sort), notice="Not sorted")
            self._sync_dropdowns()
            self.show()

    def set_bin(self, bin: int | None) -> None:
        """Filter by the decision's confidence bin (None: any); refused when it empties the
        list, which then stays as it was."""
        with self.lock:
            self._browse(lambda: self.browser.set_bin(bin), notice="No samples")
            self._sync_filters()
            self.show()

    def set_kind(self, kind: str) -> None:
        self._filter(lambda: self.browser.set_kind(kind))

    def set_top1(self, top1: str) -> None:
        self._filter(lambda: self.browser.set_top1(top1))

    def set_category(self, category: str) -> None:
        self._filter(lambda: self.browser.set_category(category))

    def set_label(self, label: str) -> None:
        self._filter(lambda: self.browser.set_label(label))

    def set_p_range(self, lo: float, hi: float) -> None:
        self._filter(lambda: self.browser.set_p_range(lo, hi))

    def _filter(self, change: Callable[[], object]) -> None:
        """A filter change; refused (the old view kept) when no sample passes them all."""
        with self.lock:
            self._browse(change, notice="No samples")
            self._sync_filters()
            self.show()

    def choose(self, category: str) -> None:
        with self.lock:
            self.labeller.choose(category)
            self._show_label()

    def set_note(self, note: str) -> None:
        with self.lock:
            if note != self.labeller.choice.note:
                self.labeller.set_note(note)
                self._show_label()

    def save(self) -> bool:
        """Confirm the choice; the page says 'saved' only once the store has it on disk."""
        with self.lock:
            lab, pred = self.labeller, self.labeller.prediction
            try:
                saved = lab.save()
            except (LabelStoreError, sqlite3.Error, OSError) as exc:
                self._show_label(error=f"Not saved: {exc}")
                self.notify("Label not saved", str(exc))
                return False
            if saved is None:
                self._show_label(notice=f"Already saved: {lab.choice.category}.")
                return True
            self.browser.labelled(pred.id, saved.category)
            self._show_label(notice=f"Saved <b>{esc(saved.category)}</b> for {esc(pred.id)}"
                             f" at {esc(saved.time[11:19])} UTC.")
            return True

    def pick(self, region: int) -> None:
        """A ranked row's click: select that region, exactly as a click on its box does."""
        with self.lock:
            self.view.session.pick(region)
            self._draw()

    def _clicked(self, x: float, y: float) -> None:
        with self.lock:
            if self.grid_on:
                self._open_tile(x, y)
            elif self.view.session.pick_at(x, y) is not None:
                self._draw()

    def _attention_changed(self) -> None:
        with self.lock:
            self._draw()

    def _quietly(self, fn: Callable[[str], None], value: str) -> None:
        if not self.quiet:
            fn(value)

    def _sync_dropdowns(self) -> None:
        """Show the browser's cell and order (after a refused change, the old ones)."""
        self.quiet = True
        try:
            self.cell.value = cell_label(self.browser, self.browser.cell)
            self.order.value = self.browser.sort
        finally:
            self.quiet = False

    def _sync_filters(self) -> None:
        """Show the browser's filters and the grid switch (after a refused change, the old
        ones)."""
        self.quiet = True
        try:
            view = self.browser.view
            self.bin.value = next(label for label, k in self.bins_of.items() if k == view.bin)
            self.kind.value = view.kind
            for handle, value in ((self.top1, view.top1), (self.suggested_filter,
                                  view.category), (self.label_filter, view.label)):
                if handle is not None:
                    handle.value = value
            if tuple(self.p_range.value) != view.p_range:
                self.p_range.value = view.p_range
            self.grid.value = self.grid_on
        finally:
            self.quiet = False

    def _index_moved(self) -> None:
        """The app's SceneIndex scored another scene (called from its thread); when it is
        done, a view that read it part-way is recomputed to hold every scene's samples."""
        self.index_line.content = text_html(f'<span class="tdu-index">'
                                            f'{esc(self.index.progress)}</span>')
        if self.index.complete:
            with self.lock:    # a filter change in flight sets `partial` before this reads it
                if self.browser.partial is not None:
                    self._browse(self.browser.refresh)
                    self._draw()

    def close(self) -> None:
        """The tab went away; the app's index stops telling it its progress."""
        if self.index is not None:
            self.index.unlisten(self._index_moved)

    # --- drawing ---
    def show(self) -> None:
        """Score and draw the browser's current sample (the index waits meanwhile)."""
        if self.index is not None:
            self.index.hold()
        pred = self.browser.current
        self.view.show(pred)
        result = self.view.session.result
        self.attention.set_words(result.encoding)
        self.instruction.content = text_html(f"&ldquo;{esc(pred.instruction)}&rdquo;") + \
            pieces_html(result.encoding)
        if self.labeller is not None:
            self.labeller.open(pred, self.view.suggestions[0])
            self._show_label()
        self._draw()

    def _draw(self) -> None:
        v, s = self.view, self.view.session
        self.image.show(self._grid_canvas() if self.grid_on else v.canvas())
        self.attention.show(s.result, s.selected)
        self.table.show(s.result, len(s.loaded.scene), s.selected, marks=v.named)
        self.named.content = self._named_html()
        b, pred = self.browser, v.prediction
        truth = "the target" if pred.label else "not the target"
        line = (f"<b>{b.pos + 1} of {len(b.order)}</b> ({esc(b.filters)}, {esc(b.sort)})<br>"
                f"<b>{esc(pred.id)}</b> in {esc(pred.image_file)}: candidate "
                f"<b>r{v.candidate}</b> (blue) is {truth} (green); p=<b>{pred.p:.4f}</b> "
                f"&rarr; <b class=\"tdu-outcome\">{esc(pred.outcome)}</b>; {top1_html(v.top1)}")
        if v.mismatch:
            line += "<br>" + mismatch_html(v.p)
        self.status.content = text_html(line + self._grid_line()
                                        + ringed_html(s.selected, v.candidate))

    def _grid_line(self) -> str:
        """With the grid on: which page of tiles the picture shows."""
        if not self.grid_on:
            return ""
        b = self.browser
        pages = self.layout.page_of(len(b.order) - 1) + 1
        return (f"<br><i>grid page {self.layout.page_of(b.pos) + 1} of {pages}: a click on a "
                f"tile opens it</i>")

    def _grid_canvas(self) -> np.ndarray:
        """The tiles of the page of the view that holds the current sample."""
        b, per = self.browser, self.layout.per_page
        start = self.layout.page_of(b.pos) * per
        samples = [b.predictions[i] for i in b.order[start:start + per]]
        return grid_canvas(self.layout, samples, self.images, current=b.pos - start)

    def _named_html(self) -> str:
        """The suggestions for a failure and the regions each names, with rank and p."""
        v = self.view
        if not v.suggestions:
            return text_html(f"<i>No suggestions: a {esc(v.prediction.outcome)} is no "
                             f"failure.</i>")
        result = v.session.result
        rank = {k: i + 1 for i, k in enumerate(result.ranked())}
        lines = []
        for sug in v.suggestions:
            named = ", ".join(f"r{k} (rank {rank[k]}, p={result.probs[k]:.4f})"
                              for k in sug.regions)
            lines.append(f"<b>{esc(sug.category)}</b>: {esc(sug.reason)}"
                         + (f'<br>&nbsp;names <span class="tdu-named">{named}</span> (magenta)'
                            if named else ""))
        return text_html("Suggested: " + "<br>".join(lines))

    def _summary_html(self) -> str:
        preds = self.source.predictions
        m = confusion(np.array([r.label for r in preds]), np.array([r.pred for r in preds]))
        return text_html(f'<div style="border-bottom:1px solid #ccc;padding-bottom:3px">'
                         f"<b>{esc(self.source.split)}</b>: {m['n']} predictions, accuracy "
                         f"{m['accuracy']:.3f}; TP {m['tp']}, FN {m['fn']}, FP {m['fp']}, "
                         f"TN {m['tn']}</div>")

    def _show_label(self, notice: str = "", error: str = "") -> None:
        lab = self.labeller
        chosen = lab.choice.category
        first = lab.suggestion
        self.suggested.content = text_html(
            f"Suggested: <b>{esc(first.category)}</b> ({esc(DESCRIPTIONS[first.category])}): "
            f"{esc(first.reason)}")
        for c, button in self.category_buttons.items():
            button.color = "indigo" if c == chosen else "gray"
        if self.note.value != lab.choice.note:
            self.note.value = lab.choice.note
        if error:
            state = error_html(error)
        elif notice:
            state = text_html(f'<span class="tdu-saved" style="color:#070">{notice}</span>')
        elif lab.unsaved:
            state = text_html(f"<b>{esc(chosen)}</b> chosen, <b>not saved</b>: Save (Enter) "
                              f"confirms it.")
        else:
            state = text_html(f"Labelled <b>{esc(chosen)}</b> ({esc(lab.saved.client or '?')},"
                              f" {esc(lab.saved.time[:19])} UTC).")
        self.label_status.content = state
        done, total = lab.store.progress(self.failure_keys)
        self.progress_bar.value = 100.0 * done / max(total, 1)
        self.progress_text.content = text_html(f'<span class="tdu-progress">{done} of {total}'
                                               f'</span> failures labelled')

    def _fit_camera(self) -> None:
        self.fitted_aspect = float(self.camera.aspect)
        self.image.fit_camera(self.camera)

    def _camera_moved(self, camera: viser.CameraHandle) -> None:
        """Refit when the canvas changes shape, not when the user pans or zooms."""
        if abs(float(camera.aspect) - self.fitted_aspect) > 0.02:
            with self.lock:
                self._fit_camera()


class DatasetApp(PageApp):
    """Dataset mode's server; `labels` (failures only) turns on the labelling controls."""

    def __init__(self, source: DataSource, *, failures: bool = False,
                 labels: LabelStore | None = None, host: str = "127.0.0.1", port: int = 8080,
                 require_token: bool = True):
        if labels is not None and not failures:
            raise ValueError("labelling is of failures: pass failures=True with labels")
        self.source, self.failures, self.labels = source, failures, labels
        self.scoring_lock = threading.Lock()
        first = Browser(source.predictions, FAILURE_CELLS if failures else CELLS).current
        source.scorer.prepare(source.scene(first))   # a model that cannot read it fails now
        self.index = SceneIndex(source, self.scoring_lock)   # one for every tab
        super().__init__(self._page, host, port, require_token)
        self.index.start()

    def stop(self) -> None:
        super().stop()
        self.index.stop()

    def _page(self, client: viser.ClientHandle) -> DatasetPage:
        labeller = (None if self.labels is None else
                    Labeller(self.labels, self.source.key, f"tdu-viewer tab {client.client_id}"))
        return DatasetPage(client.gui, client.scene, self.source, self.scoring_lock,
                           failures=self.failures, labeller=labeller, index=self.index,
                           notify=red_notice(client), camera=client.camera)
