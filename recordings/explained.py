"""Why the recorded candidate got its p: relevance over its words and regions, and occlusion
(p after hiding each word or removing each context region), for one failure of a recording.

Rerun-free, so the numbers and the table are tested without a recording. Only the one candidate
is explained: relevance is one forward and backward pass of its sequence alone, and all its
occlusions go through one `score_edits` call (core_model/scoring/probes.py `occlude_candidate`).
Still, for the demo model on a 42-region scene (one thread) relevance took 90 ms, the words' 16
occlusions 180 ms and the regions' 42 occlusions 490 ms, against 290 ms to score the scene
(whose first layer shares work between candidates, which edited sequences cannot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core_model.scoring.probes import Occlusion, occlude_candidate
from core_model.scoring.scorer import PreparedScene, Scorer, ScoreResult
from drawing.heatmap import heatmap

from .markdown import md

TOP = 8   # rows of the occlusion table


@dataclass
class FailureExplanation:
    candidate: int
    word_relevance: np.ndarray    # [words] relevance (core_model/scoring/explain.py), summed
    region_relevance: np.ndarray  # [N] relevance of each context region
    words: Occlusion              # each word masked alone
    regions: Occlusion            # each context region removed alone (the candidate's is NaN)


def explain_failure(scorer: Scorer, prepared: PreparedScene, result: ScoreResult,
                    candidate: int) -> FailureExplanation:
    """Relevance and occlusion of one candidate; `result` is the scene's scores for the
    instruction (reused as occlusion's base)."""
    explanation = scorer.explain(prepared, result.encoding, candidates=[candidate])
    words, regions = occlude_candidate(scorer, prepared, result, candidate)
    return FailureExplanation(candidate, explanation.words(candidate),
                              explanation.regions(candidate), words, regions)


def pictures(x: FailureExplanation) -> tuple[np.ndarray, np.ndarray]:
    """Two labelled heatmaps in the attention images' style: words and regions, each with a row
    of relevance scaled to its max (it has no unit) and a row of |delta p| under occlusion on
    p's own scale, so edits that barely move p stay dark instead of being scaled up."""
    def rows(relevance: np.ndarray, delta: np.ndarray) -> np.ndarray:
        top = float(np.max(relevance))
        scaled = relevance / top if top > 0 else np.zeros_like(relevance)
        return np.stack([scaled, np.clip(np.abs(np.nan_to_num(delta)), 0.0, 1.0)])

    words = heatmap(rows(x.word_relevance, x.words.selected_delta), ["relevance", "|dp| masked"],
                    x.words.units)
    n = len(x.region_relevance)
    regions = heatmap(rows(x.region_relevance, x.regions.selected_delta),
                      ["relevance", "|dp| removed"], [f"r{k}" for k in range(n)],
                      highlight=x.candidate)
    return words, regions


def biggest(occlusion: Occlusion) -> int | None:
    """The unit whose hiding moves the candidate's p most; None when none was scored."""
    delta = np.abs(occlusion.selected_delta)
    return None if np.isnan(delta).all() else int(np.nanargmax(delta))


def summary(x: FailureExplanation) -> str:
    """One line: the word and the region that moved p most."""
    base = float(x.words.base[x.candidate])
    parts = []
    w = biggest(x.words)
    if w is not None:
        parts.append(f"masking \"{x.words.units[w]}\" moves p by {x.words.selected_delta[w]:+.2f}")
    r = biggest(x.regions)
    if r is not None:
        parts.append(f"removing r{r} moves it by {x.regions.selected_delta[r]:+.2f}")
    return f"p = {base:.2f}; " + ("; ".join(parts) if parts else "nothing to occlude")


def occlusion_markdown(x: FailureExplanation) -> str:
    """The summary, the TOP words and regions by |delta p|, and the regions by relevance."""
    rows = [(f"word \"{md(u)}\"", d, rel)
            for u, d, rel in zip(x.words.units, x.words.selected_delta, x.word_relevance,
                                 strict=True)]
    rows += [(f"region r{k}", d, rel)
             for k, (d, rel) in enumerate(zip(x.regions.selected_delta, x.region_relevance,
                                              strict=True)) if not np.isnan(d)]
    rows.sort(key=lambda row: -abs(row[1]))
    base = float(x.words.base[x.candidate])
    lines = [f"### Why r{x.candidate}", md(summary(x)), "",
             f"| hidden (top {TOP} by \\|dp\\|) | dp | p after | relevance |", "|---|---|---|---|"]
    lines += [f"| {unit} | {d:+.3f} | {base + d:.3f} | {rel:.3f} |" for unit, d, rel in rows[:TOP]]
    ranked = np.argsort(-x.region_relevance)[:TOP]
    lines += ["", "regions by relevance: " + " · ".join(
        f"r{k} {x.region_relevance[k]:.3f}" for k in ranked)]
    return "\n".join(lines)
