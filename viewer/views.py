"""Reusable pieces of the page, each fed a scene, a ScoreResult and the view options.

Every piece is built on a GuiApi/SceneApi: `client.gui`/`client.scene` for one tab (the page's
normal use), `server.gui`/`server.scene` in benchmarks. A second mode (e.g. browsing a dataset's
predictions) reuses them with its own controls around them.
"""

from __future__ import annotations

import contextlib
import html
from collections.abc import Callable, Mapping

import numpy as np
import viser

from core_model import ModelConfig, ScoreResult
from core_model.model.tokenizer import Encoding

from .display import screen_to_plane
from .explain_views import METHODS, ExplainedViews, attention_explained
from .figures import EMPTY_FIGURE, PLOTLY_CONFIG, head_grid_figure, matrix_figure
from .state import ViewOptions

IMAGE_HEIGHT = 3.0   # world units of the image mesh; its width follows the aspect ratio
LAYERS_MEAN, LAYERS_ROLLOUT, HEADS_MEAN, NO_WORD = "mean over layers", "rollout", \
    "mean over heads", "(none)"
PICK_EXAMPLE = "(pick an example)"
BLANK = np.full((8, 8, 3), 255, np.uint8)


def esc(text: object) -> str:
    """Browser-supplied text (file names, instructions) only ever reaches the page escaped, and
    never through markdown: viser inlines any local image a markdown ![](path) names."""
    return html.escape(str(text))


class ImageView:
    """The canvas as an image mesh in the 3D scene, because only scene nodes report clicks
    (GUI images have no click events). Reports clicks as canvas pixels."""

    def __init__(self, scene: viser.SceneApi, on_click: Callable[[float, float], None]):
        self.scene = scene
        self.on_click = on_click
        self.handle: viser.ImageHandle | None = None
        self.size = (0, 0)
        self.shown: np.ndarray | None = None

    @property
    def world_size(self) -> tuple[float, float]:
        w, h = self.size
        return IMAGE_HEIGHT * w / max(h, 1), IMAGE_HEIGHT

    def show(self, canvas: np.ndarray) -> None:
        """Send the canvas, unless it is the one the browser has (a redraw that changed no
        box would cost the browser a JPEG decode and a texture upload for nothing)."""
        h, w = canvas.shape[:2]
        if self.handle is not None and self.size == (w, h):
            if not np.array_equal(canvas, self.shown):
                self.handle.image = canvas
                self.shown = canvas
            return
        if self.handle is not None:
            self.handle.remove()
        self.size = (w, h)
        rw, rh = self.world_size
        self.handle = self.scene.add_image("/canvas", canvas, rw, rh, format="jpeg",
                                           jpeg_quality=88, cast_shadow=False,
                                           receive_shadow=False)
        self.shown = canvas
        self.handle.on_click(self._clicked)

    def _clicked(self, event: viser.SceneNodePointerEvent) -> None:
        origin, direction = np.array(event.ray_origin), np.array(event.ray_direction)
        if abs(direction[2]) < 1e-9:
            return
        self.on_click(*self.canvas_point(origin + (-origin[2] / direction[2]) * direction))

    def canvas_point(self, world: np.ndarray) -> tuple[float, float]:
        """A point of the z = 0 plane -> canvas pixels (the mesh is centred on the origin)."""
        rw, rh = self.world_size
        return (world[0] / rw + 0.5) * self.size[0], (world[1] / rh + 0.5) * self.size[1]

    def screen_to_canvas(self, camera: viser.CameraHandle, sx: float, sy: float
                         ) -> tuple[float, float] | None:
        """A screen point (0..1) of this camera -> canvas pixels, for rectangle drags."""
        world = screen_to_plane(camera.position, camera.wxyz, float(camera.fov),
                                float(camera.aspect), sx, sy)
        return None if world is None else self.canvas_point(world)

    def fit_camera(self, camera: viser.CameraHandle) -> None:
        """Look straight at the whole image (OpenCV convention: x right, y down, so the
        camera sits at -z with -y up; the app sets the scene's up direction to match)."""
        rw, rh = self.world_size
        half_fov = float(camera.fov) / 2
        distance = 1.04 * max(rh / 2, rw / (2 * float(camera.aspect))) / np.tan(half_fov)
        camera.up_direction = (0.0, -1.0, 0.0)
        camera.position = (0.0, 0.0, -distance)
        camera.look_at = (0.0, 0.0, 0.0)


class CandidateTable:
    """Ranked candidates, one button per row: "rank. region k · p=0.1234". A click selects."""

    def __init__(self, gui: viser.GuiApi, on_pick: Callable[[int], None],
                 title: str = "Candidates (ranked)"):
        self.gui = gui
        self.folder = gui.add_folder(title)
        self.on_pick = on_pick
        self.rows: list[viser.GuiButtonHandle] = []
        self.order: list[int] = []

    def show(self, result: ScoreResult | None, num_regions: int, selected: int | None,
             marks: Mapping[int, str] | None = None,
             groups: Mapping[int, list[int]] | None = None) -> None:
        """Rank the rows; `marks` adds a note to some regions' rows (" · AE"); `groups` (head
        -> members, state.object_groups) shows one row per group, its head's, noting how many
        proposals it stands for (" · +3"). Only what changed is sent, so redrawing after a
        click stays cheap."""
        if groups is not None:
            self.order = list(groups)
        else:
            self.order = result.ranked() if result is not None else list(range(num_regions))
        marks = marks or {}
        looks = []
        for rank, k in enumerate(self.order):
            p = "-" if result is None else f"{result.probs[k]:.4f}"
            mark = f" · {marks[k]}" if k in marks else ""
            more = len(groups[k]) - 1 if groups is not None else 0
            label = f"{rank + 1}. region {k} · p={p}{mark}" + (f" · +{more}" if more else "")
            looks.append((label, "pink" if k == selected or (more and selected in groups[k])
                          else "gray"))
        if len(self.rows) != len(self.order):
            # new rows are born with their look: one message each, not three (first load)
            for row in self.rows:
                row.remove()
            with self.folder:
                self.rows = [self._row(i, *look) for i, look in enumerate(looks)]
        for row, (label, colour) in zip(self.rows, looks, strict=True):
            if row.label != label:
                row.label = label
            if row.color != colour:
                row.color = colour

    def _row(self, i: int, label: str, colour: str) -> viser.GuiButtonHandle:
        button = self.gui.add_button(label, color=colour)
        button.on_click(lambda _: self.on_pick(self.order[i]))
        return button


class InstructionBox:
    """The instruction text, example instructions to pick from and the word pieces it became,
    with split words and [UNK] marked (the paper's OOV errors)."""

    def __init__(self, gui: viser.GuiApi, examples: list[str], on_text: Callable[[str], None]):
        self.choices = list(examples)
        self.examples = gui.add_dropdown("Examples", [PICK_EXAMPLE] + self.choices)
        self.text = gui.add_text("Instruction", examples[0] if examples else "")
        self.pieces = gui.add_html("")
        self.text.on_update(lambda _: on_text(self.text.value))

        @self.examples.on_update
        def _(_) -> None:
            if self.examples.value in self.choices:
                self.text.value = self.examples.value   # fires text.on_update: rescore

    def set_examples(self, examples: list[str]) -> None:
        """Offer the examples of a newly loaded scene; the instruction text stays."""
        self.choices = list(examples)
        self.examples.options = [PICK_EXAMPLE] + self.choices
        self.examples.value = PICK_EXAMPLE

    def show(self, encoding: Encoding | None, error: str | None = None) -> None:
        self.pieces.content = error_html(error) if error else pieces_html(encoding)


def pieces_html(encoding: Encoding) -> str:
    spans = []
    for word in encoding.words:
        kind = "unk" if word.unknown else "split" if word.split else "ok"
        style = {"unk": "background:#ffd0d0;border-bottom:2px solid #d00",
                 "split": "background:#fff0c0;border-bottom:2px dashed #c80",
                 "ok": "background:#eef"}[kind]
        title = esc(f"{word.text} -> {' '.join(word.pieces)}")
        spans.append(f'<span class="tdu-word tdu-{kind}" title="{title}" style="{style};'
                     f'padding:1px 3px;margin:1px;border-radius:3px;display:inline-block">'
                     f'{esc(" ".join(word.pieces))}</span>')
    notes = []
    if encoding.corrections:
        notes.append('<span class="tdu-mended">read as typo fixes: ' + ", ".join(
            f"<s>{esc(c.wrong)}</s> &rarr; <b>{esc(c.right)}</b>" for c in encoding.corrections)
            + "</span>")
    oov = encoding.oov_words
    if oov:
        notes.append("OOV: " + ", ".join(
            f"<b>{esc(w.text)}</b> &rarr; {esc(' '.join(w.pieces))}" for w in oov))
    if encoding.truncated:
        notes.append(f"truncated from {encoding.original_length} to {len(encoding)} pieces")
    return (f'<div style="font-size:0.85em">{" ".join(spans)}'
            f'<div class="tdu-oov" style="color:#a50;margin-top:4px">{"<br>".join(notes)}</div>'
            f'</div>')


def text_html(inner: str) -> str:
    return f'<div style="font-size:0.85em;margin:2px 0">{inner}</div>'


def error_html(message: str) -> str:
    return (f'<div class="tdu-error" style="color:#b00;font-size:0.85em">'
            f'{esc(message)}</div>')


TOP_BARS = 10


def bars_html(labels: list[str], values: np.ndarray, css: str, title: str,
              top: int | None = None) -> str:
    """Labelled horizontal bars with the number printed (4 decimals), widths scaled to max;
    `top` k: only the k largest, largest first, and a line saying how many more there are."""
    values = np.asarray(values, dtype=np.float64)
    if len(labels) != len(values):
        raise ValueError(f"{len(labels)} labels for {len(values)} values")
    order = list(range(len(values)))
    more = ""
    if top is not None:
        order = [int(i) for i in np.argsort(-values, kind="stable")]
        if len(order) > top:
            more = (f'<div class="{css}-more" style="color:#666">&hellip; '
                    f'{len(order) - top} more</div>')
            order = order[:top]
    peak = float(np.max(values)) if len(values) and np.max(values) > 0 else 1.0
    rows = "".join(
        f'<tr><td style="white-space:nowrap;padding-right:4px">{esc(labels[i])}</td>'
        f'<td style="width:100%"><div style="background:#5a7;height:9px;'
        f'width:{max(0.0, 100 * values[i] / peak):.1f}%"></div></td><td class="v" style="font-family:'
        f'monospace;padding-left:4px">{values[i]:.4f}</td></tr>'
        for i in order)
    return (f'<div style="font-size:0.8em"><div style="margin:2px 0">{title}</div>'
            f'<table class="{css}" style="width:100%;border-collapse:collapse">{rows}</table>'
            f'{more}</div>')


# viser 1.1 sizes a plotly element to height = aspect x width (its docstring says width/height)
MATRIX_ASPECT = 1.15          # taller than wide: the column labels take the top


class LazyPlotly:
    """A plotly element added with its first real figure, in the place held for it. viser sends
    plotly.min.js (about 3.5 MB) with a tab's first plotly element, and every message queued
    after it waits: a page that made its matrix while it was being built showed its first
    candidate rows seconds late. `container`: the tab or folder the element belongs in."""

    def __init__(self, gui: viser.GuiApi, container, aspect: float):
        self.gui, self.container, self.aspect = gui, container, aspect
        self.slot = gui.add_html("")      # holds the element's order in its container
        self.handle: viser.GuiPlotlyHandle | None = None

    @property
    def figure(self):
        return EMPTY_FIGURE if self.handle is None else self.handle.figure

    @figure.setter
    def figure(self, figure) -> None:
        if self.handle is not None:
            self.handle.figure = figure
        elif figure is not EMPTY_FIGURE:
            with self.container:
                self.handle = self.gui.add_plotly(figure, config=PLOTLY_CONFIG,
                                                  aspect=self.aspect, order=self.slot.order)
            self.slot.remove()


class AttentionPanel:
    """Attention of one candidate's sequence: layer (each, mean, rollout) x head (each, mean),
    word -> regions for a picked piece, the candidate -> words bars, the whole matrix (values
    on hover, zoom) and every layer x head as a small map, with buttons that select one.
    `explain_by` adds the "Explain by" dropdown (viewer/explain_views.py), whose views the page
    passes to `show`."""

    def __init__(self, gui: viser.GuiApi, num_layers: int, num_heads: int,
                 options: ViewOptions, on_change: Callable[[], None], explain_by: bool = False,
                 container=None):
        """`container`: the tab or folder the panel is built in (its figures are added later,
        on the first candidate shown: LazyPlotly)."""
        self.options = options
        self.method = gui.add_dropdown("Explain by", METHODS) if explain_by else None
        self.layer = gui.add_dropdown("Layer", [LAYERS_MEAN, LAYERS_ROLLOUT]
                                      + [f"layer {i}" for i in range(num_layers)])
        self.head = gui.add_dropdown("Head", [HEADS_MEAN] + [f"head {i}" for i in range(num_heads)])
        # no hint: viser shows it as a tooltip above the dropdown, over Head
        self.word = gui.add_dropdown("Word", [NO_WORD])
        self.caption = gui.add_html("")
        gui.add_html(text_html("Attention matrix: rows attend to columns, colour scaled to "
                               "its max. Hover for values; drag to zoom, double-click to "
                               "reset."))
        self.matrix = LazyPlotly(gui, container or contextlib.nullcontext(), MATRIX_ASPECT)
        self.target_words = gui.add_html("")
        self.word_regions = gui.add_html("")
        with gui.add_folder("Every layer x head", expand_by_default=False) as folder:
            gui.add_html(text_html("bertviz's model view of this candidate's sequence, each "
                                   "map scaled to its max; a button selects that layer and "
                                   "head."))
            # off by default: the maps cost about 60 ms a rescore for the demo model and
            # grow with layers x heads (0.8 s for 12 x 12), too much for every typed key
            self.grid_on = gui.add_checkbox("Draw the grid", False)
            self.grid = LazyPlotly(gui, folder, num_layers / max(num_heads, 1))
            for i in range(num_layers):
                pick = gui.add_button_group(f"layer {i}", [f"head {h}" for h in range(num_heads)])
                pick.on_click(lambda e, i=i: self.select(i, int(e.target.value.split()[1]),
                                                         on_change))
        self.grid_of: tuple[ScoreResult, int] | None = None   # what the grid shows
        self.shown: tuple[ScoreResult, int] | None = None     # what the panel shows
        self.grid_on.on_update(lambda _: self._draw_grid())
        self.quiet = False      # set while the server itself changes a dropdown
        for handle in (self.layer, self.head, self.word, self.method):
            if handle is not None:
                handle.on_update(lambda _: self._read(on_change))

    def select(self, layer: int, head: int, on_change: Callable[[], None]) -> None:
        """Show one layer and head (a grid button): both dropdowns change, the page redraws
        once."""
        self.quiet = True
        try:
            self.layer.value, self.head.value = f"layer {layer}", f"head {head}"
        finally:
            self.quiet = False
        self._read(on_change)

    def _read(self, on_change: Callable[[], None]) -> None:
        layer, head, word = self.layer.value, self.head.value, self.word.value
        self.options.layer = ("mean" if layer == LAYERS_MEAN else "rollout"
                              if layer == LAYERS_ROLLOUT else int(layer.split()[1]))
        self.options.head = "mean" if head == HEADS_MEAN else int(head.split()[1])
        self.options.word = None if word == NO_WORD else int(word.split(":")[0])
        if self.method is not None:
            self.options.method = self.method.value
        if not self.quiet:
            on_change()

    def set_words(self, encoding: Encoding | None) -> None:
        """Word choices for a new instruction (None: it has none). Keeps the pick only while
        the view options still hold it and that piece is still there, so the dropdown never
        shows a word that tints nothing (after an upload Session.load drops the pick)."""
        options = [NO_WORD] + ([] if encoding is None
                               else [f"{i}: {p}" for i, p in enumerate(encoding.pieces)])
        current = self.word.value
        keep = self.options.word is not None and current in options
        self.quiet = True
        try:
            self.word.options = options
            self.word.value = current if keep else NO_WORD
        finally:
            self.quiet = False
        if not keep:
            self.options.word = None

    def show(self, result: ScoreResult | None, candidate: int | None,
             views: ExplainedViews | None = None) -> None:
        """`views`: what the Explain by method gives (default: attention's)."""
        if result is None or candidate is None:
            self.caption.content = text_html("<i>No scores yet: type an instruction.</i>")
            self.target_words.content = self.word_regions.content = ""
            self.matrix.figure = self.grid.figure = EMPTY_FIGURE
            self.grid_of = self.shown = None
            return
        views = views or attention_explained(result, candidate, self.options)
        layout, labels = result.layout, result.labels
        self.caption.content = text_html(
            f"Candidate <b>region {candidate}</b> (p={result.probs[candidate]:.4f}) as the "
            f"target; explained by <b>{views.method}</b>; layer <b>{self.options.layer}</b>, "
            f"head <b>{self.options.head}</b>. Bars are scaled to their max. {views.note}")
        self.target_words.content = bars_html(views.word_labels, views.target_words, "tdu-r2w",
                                              views.words_title)
        if views.word_regions is None:
            self.word_regions.content = ('<div style="font-size:0.8em;color:#666">Pick a Word '
                                         'to tint the boxes by how much it attends to them '
                                         'and see word &rarr; regions.</div>')
        else:
            shown = np.isfinite(views.word_regions)    # occlusion: not the candidate itself
            self.word_regions.content = bars_html(
                [lab for lab, s in zip(labels[layout.context], shown, strict=True) if s],
                views.word_regions[shown], "tdu-w2r", views.regions_title, top=TOP_BARS)
        self.matrix.figure = matrix_figure(views.matrix, labels,
                                           blocks=(layout.target, layout.context.start),
                                           highlight=layout.region(candidate))
        self.shown = (result, candidate)
        self._draw_grid()

    def _draw_grid(self) -> None:
        """The layer x head maps of the shown candidate, when asked for and not drawn yet (the
        grid ignores layer, head and word)."""
        drawn, shown = self.grid_of, self.shown
        if not self.grid_on.value or shown is None or (
                drawn is not None and drawn[0] is shown[0] and drawn[1] == shown[1]):
            return
        result, candidate = self.grid_of = self.shown
        self.grid.figure = head_grid_figure(result.attention_of(candidate), result.labels)


def controls_column(gui: viser.GuiApi, scene_api: viser.SceneApi, clicked: Callable,
                    controls_width: int) -> ImageView:
    """The picture, and the mode's controls (added to `gui` after this) in one column docked
    right, so the picture gets the rest of the window (a left dock left it about 530 x 420 px
    of 1600 x 1000). The column's minimize control folds it away."""
    image = ImageView(scene_api, clicked)
    gui.main_panel.dock_right()
    gui.main_panel.set_width(controls_width)
    return image


def attention_side_panel(gui: viser.GuiApi, config: ModelConfig, options: ViewOptions,
                         attention_changed: Callable, explain_by: bool = False
                         ) -> AttentionPanel:
    """The attention panel, docked below the controls' column; the split can be dragged."""
    side = gui.add_panel()
    with side.add_tab("Attention") as tab:
        attention = AttentionPanel(gui, config.num_layers, config.num_heads, options,
                                   attention_changed, explain_by, container=tab)
    side.dock_below(gui.main_panel)
    return attention


def page_frame(gui: viser.GuiApi, scene_api: viser.SceneApi, config: ModelConfig,
               options: ViewOptions, clicked: Callable, attention_changed: Callable,
               controls_width: int, explain_by: bool = False
               ) -> tuple[ImageView, AttentionPanel]:
    """What every mode's page shares: the picture, the controls' column and the attention
    panel below it."""
    image = controls_column(gui, scene_api, clicked, controls_width)
    return image, attention_side_panel(gui, config, options, attention_changed, explain_by)
