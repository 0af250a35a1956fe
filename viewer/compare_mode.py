"""Compare mode: two checkpoints on one split, sample by sample.

The page steps through the samples of a comparison cell ("A right B wrong", ...), shows both
p's and both models' rankings of the scene's candidates side by side, and sums the comparison
up as `tdu compare` does (core_model/scoring/compare.py: the same counts and McNemar's p). The
picture and the attention panel are model A's; "Attention, A and B" shows both models'
[TARGET] -> word bars and B's matrix for the selected candidate, at the layer and head the
attention panel chose. A click on a box or on a row of "Scene ranking" selects that region in
both models. The navigation events (step, go to, filter, order) are dataset mode's, so they
behave the same in both modes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import viser

from core_model import ScoreResult
from core_model.scoring.compare import PAIR_CELLS, Comparison, sorted_groups
from drawing.heatmap import heatmap

from .app import PageApp, red_notice
from .browse import compare_browser
from .dataset_mode import (
    DatasetPage,
    command,
    mismatch_html,
    ringed_html,
)
from .grid import ImageCache
from .samples import DataSource, SampleView
from .scene_index import SceneIndex
from .state import Session, ViewOptions, attention_views
from .views import BLANK, CandidateTable, bars_html, esc, page_frame, pieces_html, text_html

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


def words_side_by_side_html(results: tuple[ScoreResult, ScoreResult], candidate: int,
                            options: ViewOptions) -> str:
    """Each model's [TARGET] -> word pieces attention of one candidate, in two columns."""
    columns = []
    for model, result in zip(MODELS, results, strict=True):
        views = attention_views(result, candidate, options)
        columns.append('<div style="flex:1;min-width:0">' + bars_html(
            [f"{i}: {p}" for i, p in enumerate(result.encoding.pieces)], views.target_words,
            f"tdu-r2w-{model.lower()}", f"model {model}: p={result.probs[candidate]:.4f}")
            + "</div>")
    return (text_html(f"Region <b>{candidate}</b> ([TARGET]) &rarr; word pieces, layer "
                      f"<b>{options.layer}</b>, head <b>{options.head}</b> (the attention "
                      f"panel's choice):")
            + f'<div style="display:flex;gap:8px">{"".join(columns)}</div>')


class ComparePage(DatasetPage):
    """One tab of compare mode: dataset mode's navigation over a Comparison's cells, with a
    SampleView per model (each scores its scene once per image and instruction)."""

    def __init__(self, gui: viser.GuiApi, scene_api: viser.SceneApi, sources: tuple[DataSource,
                 DataSource], comparison: Comparison, scoring_lock: threading.Lock, *,
                 index: SceneIndex | None = None,
                 notify: Callable[[str, str], None] = lambda title, body: None,
                 camera: viser.CameraHandle | None = None):
        self.lock = threading.RLock()
        self.sources, self.comparison, self.index = sources, comparison, index
        self.source, self.labeller, self.notify, self.camera = sources[0], None, notify, camera
        self.pairs = {pair.id: pair for pair in comparison.pairs}
        self.browser = compare_browser(comparison, index)
        self.views = tuple(SampleView(s, Session(s.scorer, scoring_lock)) for s in sources)
        self.images = ImageCache(sources[0].image)
        self.view = self.views[0]   # the picture and the attention panel follow model A
        self.quiet = False

        self.image, self.attention = page_frame(gui, scene_api, sources[0].scorer.config,
                                                self.view.session.options, self._clicked,
                                                self._attention_changed, controls_width=430)
        self.summary = gui.add_html(self._summary_html())
        self.status = gui.add_html("")
        self._sample_controls(gui, "Order (by A's p)", "an id from the predictions files")
        self._filter_controls(gui)
        self._calibration_controls(gui)
        with gui.add_folder("Instruction"):
            self.instruction = gui.add_html("")
        with gui.add_folder("Rankings"):
            self.rankings = gui.add_html("")
        with gui.add_folder("Attention, A and B"):
            self.both_words = gui.add_html("")
            self.matrix_b = gui.add_image(BLANK, label="model B's attention matrix: rows "
                                          "attend to columns, colour scaled to its max",
                                          format="png")
        self.table = CandidateTable(gui, self.pick, title="Scene ranking (A; B's p beside)")
        command(gui, "Next sample", "N", lambda: self.step(1))
        command(gui, "Previous sample", "P", lambda: self.step(-1))
        self._start()

    def show(self) -> None:
        """Score the current sample with both models (each reuses its scoring when only the
        candidate changed) and draw it (the index waits meanwhile)."""
        if self.index is not None:
            self.index.hold()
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

    def pick(self, region: int) -> None:
        """A ranked row's click: select that region in both models."""
        with self.lock:
            for view in self.views:
                view.session.pick(region)
            self._draw()

    def _clicked(self, x: float, y: float) -> None:
        with self.lock:
            if self.grid_on:
                self._open_tile(x, y)
                return
            k = self.view.session.pick_at(x, y)
            if k is not None:
                self.views[1].session.pick(k)
                self._draw()

    def _draw(self) -> None:
        v, s = self.view, self.view.session
        self.image.show(self._grid_canvas() if self.grid_on else v.canvas())
        self.attention.show(s.result, s.selected)
        self._draw_both(s.selected)
        b, pair = self.browser, self.pairs[v.prediction.id]
        truth = "the target" if pair.a.label else "not the target"
        line = (f"<b>{b.pos + 1} of {len(b.order)}</b> ({esc(b.filters)}, {esc(b.sort)})<br>"
                f"<b>{esc(pair.id)}</b> in {esc(pair.a.image_file)}: candidate "
                f"<b>r{v.candidate}</b> (blue) is {truth} (green): "
                f'<b class="tdu-pair-cell">{esc(pair.cell)}</b>')
        for model, view in zip(MODELS, self.views, strict=True):
            pred = view.prediction
            line += (f"<br>{model}: p=<b>{pred.p:.4f}</b> &rarr; "
                     f'<b class="tdu-outcome-{model.lower()}">{esc(pred.outcome)}</b>')
            if view.mismatch:
                line += " " + mismatch_html(view.p)
        self.status.content = text_html(line + self._grid_line()
                                        + ringed_html(s.selected, v.candidate))

    def _draw_both(self, selected: int) -> None:
        """The ranked rows (A's order, B's p and rank beside) and both models' attention of
        the selected region; B's maps are computed for that region only."""
        a, b = (view.session.result for view in self.views)
        rank_b = {k: i + 1 for i, k in enumerate(b.ranked())}
        marks = {k: f"B {b.probs[k]:.4f} (#{rank_b[k]})" for k in range(len(b.probs))}
        self.table.show(a, len(a.probs), selected, marks=marks)
        options = self.view.session.options
        self.both_words.content = words_side_by_side_html((a, b), selected, options)
        matrix = attention_views(b, selected, options).matrix
        self.matrix_b.image = heatmap(matrix, b.labels, b.labels,
                                      blocks=(b.layout.target, b.layout.context.start),
                                      highlight=b.layout.region(selected))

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
        self.index = SceneIndex(sources[0], self.scoring_lock)   # model A's, for every tab
        super().__init__(self._page, host, port, require_token)
        self.index.start()

    def stop(self) -> None:
        super().stop()
        self.index.stop()

    def _page(self, client: viser.ClientHandle) -> ComparePage:
        return ComparePage(client.gui, client.scene, self.sources, self.comparison,
                           self.scoring_lock, index=self.index, notify=red_notice(client),
                           camera=client.camera)
