"""One browser tab's state: its scene, instruction, scores, selection and attention choices.

Nothing here knows about viser, so every rule of the page (what is selected, what a click hits,
which attention numbers are shown) is tested without a browser.
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass, field

import numpy as np

from core_model import PreparedScene, Scene, Scorer, ScoreResult
from core_model.data.boxes import iou_matrix
from core_model.scoring.attention import Head, Layer, select
from drawing.boxes import draw_boxes, tint_regions
from drawing.legend import attention_legend, compose, legend

from .display import Display, scaled_image


@dataclass
class ViewOptions:
    threshold: float = 0.5          # the paper's decision threshold
    hide_below: bool = False        # hide boxes under the threshold instead of dimming them
    layer: Layer = "mean"
    head: Head = "mean"
    word: int | None = None         # sequence position of the picked word piece
    per_object: bool = False        # one box per object: overlapping proposals grouped
    method: str = "attention"       # "Explain by" (viewer/explain_views.py METHODS)


@dataclass
class LoadedScene:
    """A scene with everything derived from it once: model inputs and the scaled picture."""

    scene: Scene
    name: str
    prepared: PreparedScene
    display: Display
    picture: np.ndarray             # the image at display size
    boxes: np.ndarray               # boxes in display pixels
    examples: list[str] = field(default_factory=list)


@dataclass
class AttentionViews:
    matrix: np.ndarray                # [L, L] rows attend to columns
    target_words: np.ndarray          # [T] the candidate's [TARGET] token -> word pieces
    word_regions: np.ndarray | None   # [N] the picked piece -> context regions


def attention_views(result: ScoreResult, candidate: int, options: ViewOptions) -> AttentionViews:
    """What the page shows of one candidate's sequence, for the chosen layer and head."""
    layout = result.layout
    matrix = select(result.attention_of(candidate), options.layer, options.head)
    return AttentionViews(matrix=matrix, target_words=matrix[layout.target, layout.text],
                          word_regions=None if options.word is None
                          else matrix[options.word, layout.context])


SAME_OBJECT_IOU = 0.5


def object_groups(boxes: np.ndarray, ranked: list[int], iou: float = SAME_OBJECT_IOU
                  ) -> dict[int, list[int]]:
    """Proposals of one object, greedily down the ranking (ScoreResult.ranked): the best box
    not yet taken heads a group of every untaken box overlapping it by IoU >= `iou`. Head ->
    its members (head first, then by rank), heads in rank order."""
    if not 0 < iou <= 1:
        raise ValueError(f"IoU threshold must be in (0, 1], got {iou}")
    overlap = iou_matrix(boxes, boxes) >= iou
    free = np.ones(len(boxes), bool)
    groups: dict[int, list[int]] = {}
    if sorted(ranked) != list(range(len(boxes))):
        raise ValueError(f"the ranking must name each of the {len(boxes)} boxes once")
    for k in ranked:
        if free[k]:
            members = [j for j in ranked if free[j] and overlap[k, j]]
            free[members] = False
            groups[k] = members
    return groups


def nothing_above(result: ScoreResult, threshold: float) -> str | None:
    """What to say when no region reaches the threshold (None when one does)."""
    best = result.best
    if result.probs[best] >= threshold:
        return None
    return f"no box above p {threshold:g}: the best is r{best} at {result.probs[best]:.3f}"


def candidate_at(boxes: np.ndarray, x: float, y: float) -> int | None:
    """The smallest box containing image point (x, y): nested boxes stay pickable."""
    b = np.asarray(boxes)
    inside = (b[:, 0] <= x) & (x <= b[:, 2]) & (b[:, 1] <= y) & (y <= b[:, 3])
    if not inside.any():
        return None
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return int(np.where(inside)[0][np.argmin(area[inside])])


class Session:
    """What one tab shows; the page (app.py) serialises calls with its own lock."""

    def __init__(self, scorer: Scorer, scoring_lock: threading.Lock | None = None):
        self.scorer = scorer
        # dataset mode passes one lock for all tabs; interactive pages are serialised by the
        # app's ScoringQueue instead (viewer/scheduler.py)
        self.scoring_lock = scoring_lock or threading.Lock()
        self.loaded: LoadedScene | None = None
        self.result: ScoreResult | None = None
        self.instruction = ""
        self.options = ViewOptions()
        self.picked: int | None = None    # the user's choice; None follows the best candidate

    def load(self, scene: Scene, name: str, examples: list[str] | None = None,
             prepared: PreparedScene | None = None) -> LoadedScene:
        """Prepare a scene (raises SceneError when the model cannot read it); the old one stays
        until this succeeds. `prepared`: this scene, prepared before."""
        if scene.image is None:
            raise ValueError("the viewer shows a scene's image: this scene has none")
        if prepared is None or prepared.scene is not scene:
            with self.scoring_lock:
                prepared = self.scorer.prepare(scene)
        display = Display.fit(scene.width, scene.height)
        self.loaded = LoadedScene(scene=scene, name=name, prepared=prepared, display=display,
                                  picture=scaled_image(scene.image, display),
                                  boxes=scene.boxes * display.scale,
                                  examples=list(examples or []))
        self.result, self.picked, self.options.word = None, None, None
        return self.loaded

    def rescore(self, instruction: str, known: ScoreResult | None = None) -> ScoreResult:
        """Rescore for a new instruction (EmptyInstructionError etc. propagate, clearing the
        scores so stale probabilities are never shown for a different text). `known`: the
        loaded scene's result for it, scored before; this tab's maps stay its own."""
        self.instruction = instruction
        self.result = None
        if known is not None:
            result = dataclasses.replace(known, maps=dict(known.maps))
        else:
            with self.scoring_lock:
                result = self.scorer.score(self.loaded.prepared, instruction)  # maps on request
        self.result = result
        if self.options.word is not None and self.options.word >= result.layout.text_len:
            self.options.word = None
        return result

    @property
    def selected(self) -> int | None:
        if self.picked is not None:
            return self.picked
        return None if self.result is None else self.result.best

    def pick(self, k: int | None) -> None:
        if k is not None and not 0 <= k < len(self.loaded.scene):
            raise IndexError(f"candidate {k} out of range 0..{len(self.loaded.scene) - 1}")
        self.picked = k

    def pick_at(self, x: float, y: float) -> int | None:
        """Select the drawn candidate under canvas pixel (x, y); a miss keeps the selection."""
        point = self.loaded.display.to_image(x, y)
        groups = self.groups()                   # per object: only the drawn boxes are hit
        shown = list(range(len(self.loaded.scene))) if groups is None else list(groups)
        hit = None if point is None else candidate_at(self.loaded.scene.boxes[shown], *point)
        k = None if hit is None else shown[hit]
        if k is not None:
            self.pick(k)
        return k

    def groups(self) -> dict[int, list[int]] | None:
        """The per-object groups (object_groups) when that mode is on and there are scores."""
        if not self.options.per_object or self.result is None:
            return None
        return object_groups(self.loaded.scene.boxes, self.result.ranked())

    def tint(self) -> np.ndarray | None:
        """[N] weights to tint the boxes by (None: no tint): the picked word's attention."""
        if self.options.word is None:
            return None
        return attention_views(self.result, self.selected, self.options).word_regions

    tint_title = "attn"                  # the tint legend's title

    def canvas(self) -> np.ndarray:
        """The picture: boxes coloured by p, tinted by the picked word's attention, legends."""
        ld, opts = self.loaded, self.options
        picture = ld.picture
        weights = None if self.result is None else self.tint()
        if weights is not None:
            picture = tint_regions(picture, ld.boxes, weights)
        probs = None if self.result is None else self.result.probs
        groups = self.groups()
        drawn = draw_boxes(picture, ld.boxes, probs, threshold=opts.threshold,
                           hide_below=opts.hide_below,
                           best=None if probs is None else self.result.best,
                           selected=self.selected,
                           grouped=None if groups is None
                           else {k: len(m) - 1 for k, m in groups.items()},
                           note=None if probs is None
                           else nothing_above(self.result, opts.threshold))
        return compose(drawn, legend(ld.display.height, "p(target)", marker=opts.threshold),
                       attention_legend(ld.display.height, shown=weights is not None,
                                        title=self.tint_title))
