"""Compare mode: two checkpoints on one split, sample by sample.

The page steps through the samples of a comparison cell ("A right B wrong", ...), shows both
p's and both models' rankings of the scene's candidates side by side, and sums the comparison
up as `tdu compare` does (core_model/scoring/compare.py: the same counts and McNemar's p). The
picture and the attention panel are model A's; the navigation events (step, go to, filter,
order) are dataset mode's, so they behave the same in both modes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import viser

from core_model import ScoreResult
from core_model.scoring.compare import PAIR_CELLS, Comparison, sorted_groups

from .app import PageApp, red_notice
from .browse import SORTS, compare_browser
from .dataset_mode import (
    NEXT,
    PREVIOUS,
    STEP,
    DatasetPage,
    cell_label,
    command,
    mismatch_html,
    ringed_html,
)
from .samples import DataSource, SampleView
from .state import Session
from .views import esc, page_frame, pieces_html, text_html

MODELS = ("A", "B")


def ranking_html(model: str, result: ScoreResult, candidate: int) -> str:
    """One model's ranked table of p over every candidate of the scene; the scored one bold."""
    scored = ' class="tdu-cand" style="font-weight:bold;color:#1f5fbf"'
    rows = "".join(
        f'<tr{scored if k == candidate else ""}><td>{rank + 1}.</td><td>r{k}</td>'
        f'<td style="font-family:monospace">{result.probs[k]:.4f}</td></tr>'
        for rank, k in enumerate(result.ranked()))
    return (f'<table class="tdu-rank-{model.lower()}" cellpadding="1" '
            f'style="border-collapse:collapse">'
            f'<tr><th colspan="3" style="text-align:left">model {model}</th></tr>{rows}</table>')


class ComparePage(DatasetPage):
    """One tab of compare mode: dataset mode's navigation over a Comparison's cells, with a
    SampleView per model (each scores its scene once per image and instruction)."""

    def __init__(self, gui: viser.GuiApi, scene_api: viser.SceneApi, sources: tuple[DataSource,
                 DataSource], comparison: Comparison, scoring_lock: threading.Lock, *,
                 notify: Callable[[str, str], None] = lambda title, body: None,
                 camera: viser.CameraHandle | None = None):
        self.lock = threading.RLock()
        self.sources, self.comparison = sources, comparison
        self.source, self.labeller, self.notify, self.camera = sources[0], None, notify, camera
        self.pairs = {pair.id: pair for pair in comparison.pairs}
        self.browser = compare_browser(comparison)
        self.views = tuple(SampleView(s, Session(s.scorer, scoring_lock)) for s in sources)
        self.view = self.views[0]   # the picture and the attention panel follow model A
        self.quiet = False

        self.image, self.attention = page_frame(gui, scene_api, sources[0].scorer.config,
                                                self.view.session.options, self._clicked,
                                                self._attention_changed, controls_width=430)
        self.summary = gui.add_html(self._summary_html())
        self.status = gui.add_html("")
        with gui.add_folder("Samples"):
            self.labels_of = {cell_label(self.browser, c): c for c in self.browser.cells}
            self.cell = gui.add_dropdown("Show", list(self.labels_of))
            self.order = gui.add_dropdown("Order (by A's p)", list(SORTS))
            self.step_buttons = gui.add_button_group(STEP, (PREVIOUS, NEXT))
            self.goto = gui.add_text("Sample id", "", hint="an id from the predictions files")
            self.go = gui.add_button("Go to id")
            self.nav = gui.add_html("")
        self.cell.on_update(lambda _: self._quietly(self.set_cell,
                                                    self.labels_of[self.cell.value]))
        self.order.on_update(lambda _: self._quietly(self.set_sort, self.order.value))
        self.step_buttons.on_click(lambda e: self.step(-1 if e.target.value == PREVIOUS else 1))
        self.go.on_click(lambda _: self.go_to(self.goto.value))
        with gui.add_folder("Instruction"):
            self.instruction = gui.add_html("")
        with gui.add_folder("Rankings"):
            self.rankings = gui.add_html("")
        command(gui, "Next sample", "N", lambda: self.step(1))
        command(gui, "Previous sample", "P", lambda: self.step(-1))
        self.show()
        if camera is not None:
            self._fit_camera()
            camera.on_update(self._camera_moved)

    def show(self) -> None:
        """Score the current sample with both models (each reuses its scoring when only the
        candidate changed) and draw it."""
        pair = self.pairs[self.browser.current.id]
        for view, pred in zip(self.views, (pair.a, pair.b), strict=True):
            view.show(pred)
        result = self.view.session.result
        self.attention.set_words(result.encoding)
        self.instruction.content = text_html(f"&ldquo;{esc(pair.a.instruction)}&rdquo;") + \
            pieces_html(result.encoding)
        self.rankings.content = (
            '<div style="display:flex;gap:14px;font-size:0.8em">'
            + "".join(ranking_html(m, v.session.result, v.candidate)
                      for m, v in zip(MODELS, self.views, strict=True)) + "</div>")
        self._draw()

    def _draw(self) -> None:
        v, s = self.view, self.view.session
        self.image.show(v.canvas())
        self.attention.show(s.result, s.selected)
        b, pair = self.browser, self.pairs[v.prediction.id]
        truth = "the target" if pair.a.label else "not the target"
        line = (f"<b>{b.pos + 1} of {len(b.order)}</b> ({esc(b.cell)}, {esc(b.sort)})<br>"
                f"<b>{esc(pair.id)}</b> in {esc(pair.a.image_file)}: candidate "
                f"<b>r{v.candidate}</b> (blue) is {truth} (green): "
                f'<b class="tdu-pair-cell">{esc(pair.cell)}</b>')
        for model, view in zip(MODELS, self.views, strict=True):
            pred = view.prediction
            line += (f"<br>{model}: p=<b>{pred.p:.4f}</b> &rarr; "
                     f'<b class="tdu-outcome-{model.lower()}">{esc(pred.outcome)}</b>')
            if view.mismatch:
                line += " " + mismatch_html(view.p)
        self.status.content = text_html(line + ringed_html(s.selected, v.candidate))

    def _summary_html(self) -> str:
        groups = self.comparison.by_kind()
        overall = self.comparison.overall
        head = "".join(f"<th>{esc(c)}</th>" for c in PAIR_CELLS)
        rows = "".join(
            f"<tr><td>{esc(g)}</td><td>{m.n}</td>"
            + "".join(f"<td>{m.counts[c]}</td>" for c in PAIR_CELLS)
            + f"<td>{m.p:.3g}</td></tr>" for g, m in sorted_groups(groups))
        a, b = (esc(s.checkpoint) for s in self.sources)
        counts = ", ".join(f"{esc(c)} {overall.counts[c]}" for c in PAIR_CELLS)
        return text_html(
            f'<div class="tdu-compare-summary" style="border-bottom:1px solid #ccc;'
            f'padding-bottom:3px">A: {a}<br>B: {b}<br><b>{esc(self.source.split)}</b>: '
            f"{overall.n} samples; {counts}; McNemar p={overall.p:.3g}"
            f'<table cellpadding="2" style="font-size:0.9em;border-collapse:collapse;'
            f'margin-top:3px">'
            f"<tr><th>instructions</th><th>n</th>{head}<th>McNemar p</th></tr>{rows}</table>"
            f"</div>")


class CompareApp(PageApp):
    """Compare mode's server: every tab browses the same comparison on its own."""

    def __init__(self, sources: tuple[DataSource, DataSource], comparison: Comparison, *,
                 host: str = "127.0.0.1", port: int = 8080, require_token: bool = True):
        self.sources, self.comparison = sources, comparison
        self.scoring_lock = threading.Lock()
        first = compare_browser(comparison).current
        for source in sources:              # a model that cannot read the scenes fails now
            source.scorer.prepare(source.scene(first))
        super().__init__(self._page, host, port, require_token)

    def _page(self, client: viser.ClientHandle) -> ComparePage:
        return ComparePage(client.gui, client.scene, self.sources, self.comparison,
                           self.scoring_lock, notify=red_notice(client), camera=client.camera)
