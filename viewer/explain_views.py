"""What the attention panel shows of the selected candidate under each "Explain by" method.

attention and rollout read the scorer's attention maps (the Layer/Head choices apply; rollout
fuses the layers, so Layer is ignored). relevance and gradient x input
(core_model/scoring/explain.py) give only the candidate's row, the head's token over every
position, so the matrix stays attention's and the bars switch. occlusion
(core_model/scoring/probes.py) gives how much p drops when each word, or each other region, is
hidden alone. The computed methods run only when asked, for one candidate, and are kept per
instruction and selection, so typing and redrawing cost what they did before.
"""

from __future__ import annotations

import html
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core_model import PreparedScene, Scene, Scorer, ScoreResult
from core_model.scoring.attention import select
from core_model.scoring.probes import occlude_candidate

from .state import LoadedScene, Session, ViewOptions

METHODS = ("attention", "rollout", "relevance", "gradient x input", "occlusion")
TINT_TITLES = dict(zip(METHODS, ("attn", "rollout", "relevance", "grad x in", "p drop"),
                       strict=True))
_CORE_METHOD = {"relevance": "relevance", "gradient x input": "grad_input"}


@dataclass
class ExplainedViews:
    method: str
    matrix: np.ndarray               # [L, L] the attention matrix shown (rollout's for rollout)
    word_labels: list[str]           # one per bar of `target_words`
    target_words: np.ndarray         # the candidate -> words bars
    words_title: str                 # HTML, like regions_title
    word_regions: np.ndarray | None  # [N] region bars and box tint; NaN where undefined
    regions_title: str
    note: str                        # what this method gives, for the caption


def attention_explained(result: ScoreResult, candidate: int, options: ViewOptions
                        ) -> ExplainedViews:
    """attention (Layer/Head apply) or rollout (Head applies): matrix, [TARGET] -> pieces,
    and the picked piece -> regions."""
    rollout = options.method == "rollout"
    layout, pieces, w = result.layout, result.encoding.pieces, options.word
    matrix = select(result.attention_of(candidate), "rollout" if rollout else options.layer,
                    options.head)
    return ExplainedViews(
        "rollout" if rollout else "attention", matrix,
        [f"{i}: {p}" for i, p in enumerate(pieces)], matrix[layout.target, layout.text],
        f"region {candidate} ([TARGET]) &rarr; word pieces",
        None if w is None else matrix[w, layout.context],
        "" if w is None else f"{html.escape(pieces[w])} (piece {w}) &rarr; regions, largest "
                             f"first",
        "Attention shows where tokens look, not why the model decided."
        + (" Rollout fuses the layers: Layer does not apply." if rollout else ""))


class Explainer:
    """One tab's explanations, cached for the current scene and instruction."""

    def __init__(self, scorer: Scorer):
        self.scorer = scorer
        self.cache: dict[tuple, object] = {}
        self.key: tuple | None = None

    def clear(self) -> None:
        """A new scene: nothing cached belongs to it."""
        self.cache, self.key = {}, None

    def views(self, prepared: PreparedScene, result: ScoreResult, candidate: int,
              options: ViewOptions) -> ExplainedViews:
        if options.method not in METHODS:
            raise ValueError(f"explain by one of {', '.join(METHODS)}, not {options.method!r}")
        if options.method in ("attention", "rollout"):
            return attention_explained(result, candidate, options)
        matrix = select(result.attention_of(candidate), options.layer, options.head)
        piece_labels = [f"{i}: {p}" for i, p in enumerate(result.encoding.pieces)]
        if options.method in _CORE_METHOD:
            core = _CORE_METHOD[options.method]
            explanation = self._cached(prepared, result, candidate, "explain", lambda: (
                self.scorer.explain(prepared, result.encoding, [candidate])))
            return ExplainedViews(
                options.method, matrix, piece_labels, explanation.pieces(candidate, core),
                f"word piece &rarr; {options.method} of region {candidate}",
                explanation.regions(candidate, core),
                f"region &rarr; {options.method} of region {candidate}, largest first",
                f"{options.method.capitalize()} gives only the candidate's row (the head's "
                f"token): the bars and the tint are that row, whatever Word is picked; the "
                f"matrix stays attention's.")
        words, regions = self._cached(prepared, result, candidate, "occlusion", lambda: (
            occlude_candidate(self.scorer, prepared, result, candidate)))
        return ExplainedViews(
            options.method, matrix, words.units, -words.selected_delta,
            f"p(region {candidate}) drop when the word is masked",
            -regions.selected_delta,
            f"p(region {candidate}) drop when the region is removed, largest first",
            "Occlusion gives a change in p per word and per region (negative: p rose), no "
            "matrix row: the bars and the tint switch, the matrix stays attention's.")

    def _cached(self, prepared: PreparedScene, result: ScoreResult, candidate: int, kind: str,
                compute: Callable[[], object]):
        key = (id(prepared), tuple(result.encoding.ids))
        if key != self.key:
            self.cache, self.key = {}, key
        if (kind, candidate) not in self.cache:
            self.cache[kind, candidate] = compute()
        return self.cache[kind, candidate]


class ExplainSession(Session):
    """A Session whose box tint and panel follow the "Explain by" method."""

    def __init__(self, scorer: Scorer):
        super().__init__(scorer)
        self.explainer = Explainer(scorer)

    def load(self, scene: Scene, name: str, examples: list[str] | None = None,
             prepared: PreparedScene | None = None) -> LoadedScene:
        loaded = super().load(scene, name, examples, prepared)
        self.explainer.clear()
        return loaded

    @property
    def tint_title(self) -> str:
        return TINT_TITLES.get(self.options.method, "attn")

    def explained(self) -> ExplainedViews | None:
        """The selected candidate's views (None before scores)."""
        if self.result is None:
            return None
        with self.scoring_lock:
            return self.explainer.views(self.loaded.prepared, self.result, self.selected,
                                        self.options)

    def tint(self) -> np.ndarray | None:
        """The method's region values, where it supports the candidate (p drops, relevance
        is positive); undefined ones (the candidate's own occlusion) tint nothing."""
        views = self.explained()
        if views is None or views.word_regions is None:
            return None
        return np.clip(np.nan_to_num(views.word_regions, nan=0.0), 0.0, None)
