"""Counterfactual probes: what p becomes when words or context regions are taken away, and a
second instruction scored on the same scene.

A word is hidden in one of WORD_MODES: "mask" puts the tokenizer's [MASK] id in place of each of
its pieces (the sequence keeps its length), "drop" removes its pieces. A context region is
removed from the scene: from every sequence's context and from the candidates, so an edited
input is exactly a smaller scene, and `Scorer.score` of it gives the same p. All edits of a
scene and their candidates go through the model as one set of rows, chunked as the scorer
chunks a scene, so a scene's probes take as few forward passes as the batch size allows.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..data.scene import Scene
from ..model.batching import pad_ids, pad_index
from ..model.model import Batch
from ..model.tokenizer import Encoding, Word
from .calibration import probabilities
from .scorer import PreparedScene, Scorer, ScoreResult

WORD_MODES = ("mask", "drop")


@dataclass(frozen=True)
class Edit:
    """Words (indices into `Encoding.words`) to hide and context regions to remove."""

    words: frozenset[int] = frozenset()
    regions: frozenset[int] = frozenset()


def edited_encoding(encoding: Encoding, words: Collection[int], mode: str, mask_id: int
                    ) -> Encoding:
    """The encoding with these words masked or dropped; its text spells the edit."""
    if mode not in WORD_MODES:
        raise ValueError(f"word mode must be one of {', '.join(WORD_MODES)}, not {mode!r}")
    hidden = {int(w) for w in words}
    if any(not 0 <= w < len(encoding.words) for w in hidden):
        raise IndexError(f"words {sorted(hidden)} asked for; the instruction has "
                         f"{len(encoding.words)}")
    ids, pieces, piece_word, kept, texts = [encoding.ids[0]], [encoding.pieces[0]], [None], [], []
    for index, word in enumerate(encoding.words):
        if index in hidden and mode == "drop":
            continue
        masked = index in hidden
        text = "[MASK]" if masked else word.text
        start = sum(len(t) + 1 for t in texts)
        word_pieces = ["[MASK]"] * len(word.pieces) if masked else list(word.pieces)
        positions = list(range(len(ids), len(ids) + len(word_pieces)))
        ids += ([mask_id] * len(word_pieces) if masked
                else [encoding.ids[p] for p in word.positions])
        pieces += word_pieces
        piece_word += [len(kept)] * len(word_pieces)
        kept.append(Word(text, start, start + len(text), word_pieces, positions))
        texts.append(text)
    ids.append(encoding.ids[-1])
    pieces.append(encoding.pieces[-1])
    piece_word.append(None)
    return Encoding(text=" ".join(texts), ids=ids, pieces=pieces, words=kept,
                    original_length=len(ids), piece_word=piece_word)


def edited_scene(scene: Scene, regions: Collection[int]) -> Scene:
    """The scene without these regions (what a region edit scores)."""
    keep = np.setdiff1d(np.arange(len(scene)), np.asarray(sorted(regions), dtype=np.int64))
    return Scene(boxes=scene.boxes[keep], image=scene.image,
                 features=None if scene.features is None else scene.features[keep],
                 width=scene.width, height=scene.height)


def score_edits(scorer: Scorer, scene: Scene | PreparedScene, instruction: str | Encoding,
                edits: Sequence[Edit], *, word_mode: str = "mask",
                candidates: Collection[int] | None = None) -> np.ndarray:
    """[edits, N] p of each candidate under each edit; NaN for a removed region's own candidate
    and for candidates not asked for (`candidates`, default all)."""
    prepared = scene if isinstance(scene, PreparedScene) else scorer.prepare(scene)
    encoding = scorer.encode(instruction)
    n = prepared.region_loc.shape[0]
    wanted = range(n) if candidates is None else sorted({int(k) for k in candidates})
    if any(not 0 <= k < n for k in wanted):
        raise IndexError(f"candidates {list(wanted)} asked for; the scene has {n}")
    rows, ids, contexts = [], [], []
    for v, edit in enumerate(edits):
        if any(not 0 <= r < n for r in edit.regions):
            raise IndexError(f"edit {v} removes regions {sorted(edit.regions)}; the scene "
                             f"has {n}")
        text = edited_encoding(encoding, edit.words, word_mode, scorer.tokenizer.mask_id).ids
        context = [r for r in range(n) if r not in edit.regions]
        for k in wanted:
            if k not in edit.regions:
                rows.append((v, k))
                ids.append(text)
                contexts.append(context)
    probs = np.full((len(edits), n), np.nan)
    if not rows:
        return probs
    longest = max(len(t) for t in ids) + 1 + max(len(c) for c in contexts)
    chunk = scorer.chunk_size(longest)
    logits = [_logits(scorer, prepared, ids[i:i + chunk], contexts[i:i + chunk],
                      [k for _, k in rows[i:i + chunk]]) for i in range(0, len(rows), chunk)]
    where = np.array(rows)
    probs[where[:, 0], where[:, 1]] = probabilities(np.concatenate(logits), scorer.temperature)
    return probs


@torch.inference_mode()
def _logits(scorer: Scorer, prepared: PreparedScene, ids: list[list[int]],
            contexts: list[list[int]], targets: list[int]) -> np.ndarray:
    input_ids, text_mask = pad_ids(ids)
    context_index, context_mask = pad_index(contexts)
    batch = Batch(input_ids=input_ids, text_mask=text_mask, regions=prepared.regions,
                  region_loc=prepared.region_loc,
                  target_index=torch.as_tensor(targets, dtype=torch.long),
                  context_index=context_index, context_mask=context_mask, regions_encoded=True)
    return scorer.model(batch).logits.float().numpy()


@dataclass
class Occlusion:
    """p of every scored candidate after hiding each unit (a word or a context region) alone."""

    kind: str                 # "word (mask)", "word (drop)" or "region"
    units: list[str]          # the words, or "region k"
    base: np.ndarray          # [N] p of the unedited scene
    probs: np.ndarray         # [units, N], NaN for a removed candidate or one not scored
    selected: int             # the candidate asked about (default: the top one)
    top: int                  # the unedited scene's top candidate

    def delta(self, candidate: int) -> np.ndarray:
        """[units]: p(candidate) after the edit minus before."""
        return self.probs[:, candidate] - self.base[candidate]

    @property
    def selected_delta(self) -> np.ndarray:
        return self.delta(self.selected)

    @property
    def top_delta(self) -> np.ndarray:
        return self.delta(self.top)


def occlude_words(scorer: Scorer, scene: Scene | PreparedScene, instruction: str | Encoding, *,
                  mode: str = "mask", selected: int | None = None,
                  candidates: Collection[int] | None = None) -> Occlusion:
    """Hide each word alone (`mode` "mask" or "drop"); p of `candidates` (default all, always
    with the selected and the top one)."""
    prepared, encoding, base, selected, top, wanted = _start(scorer, scene, instruction,
                                                             selected, candidates)
    edits = [Edit(words=frozenset({w})) for w in range(len(encoding.words))]
    probs = score_edits(scorer, prepared, encoding, edits, word_mode=mode, candidates=wanted)
    return Occlusion(f"word ({mode})", [w.text for w in encoding.words], base, probs,
                     selected, top)


def occlude_regions(scorer: Scorer, scene: Scene | PreparedScene, instruction: str | Encoding,
                    *, selected: int | None = None, candidates: Collection[int] | None = None
                    ) -> Occlusion:
    """Remove each context region alone from the scene (its own candidate's p is NaN)."""
    prepared, encoding, base, selected, top, wanted = _start(scorer, scene, instruction,
                                                             selected, candidates)
    n = len(base)
    edits = [Edit(regions=frozenset({r})) for r in range(n)]
    probs = score_edits(scorer, prepared, encoding, edits, candidates=wanted)
    return Occlusion("region", [f"region {r}" for r in range(n)], base, probs, selected, top)


def occlude_candidate(scorer: Scorer, scene: Scene | PreparedScene, result: ScoreResult,
                      candidate: int, *, mode: str = "mask") -> tuple[Occlusion, Occlusion]:
    """Each word hidden alone and each context region removed alone, p of this one candidate
    only, in one `score_edits` call: what a recording needs per failure (words + regions rows
    of one sequence each). `result` is the unedited scene's scores (reused, not recomputed);
    the two Occlusions equal `occlude_words` and `occlude_regions` of the candidate."""
    prepared = scene if isinstance(scene, PreparedScene) else scorer.prepare(scene)
    encoding, base = result.encoding, result.probs
    n = len(base)
    if n != prepared.region_loc.shape[0]:
        raise ValueError(f"the scores are of {n} regions; the scene has "
                         f"{prepared.region_loc.shape[0]}")
    if not 0 <= candidate < n:
        raise IndexError(f"candidate {candidate}; the scene has {n}")
    words = len(encoding.words)
    edits = ([Edit(words=frozenset({w})) for w in range(words)]
             + [Edit(regions=frozenset({r})) for r in range(n)])
    probs = score_edits(scorer, prepared, encoding, edits, word_mode=mode,
                        candidates=[candidate])
    return (Occlusion(f"word ({mode})", [w.text for w in encoding.words], base, probs[:words],
                      candidate, result.best),
            Occlusion("region", [f"region {r}" for r in range(n)], base, probs[words:],
                      candidate, result.best))


def _start(scorer: Scorer, scene: Scene | PreparedScene, instruction: str | Encoding,
           selected: int | None, candidates: Collection[int] | None
           ) -> tuple[PreparedScene, Encoding, np.ndarray, int, int, set[int] | None]:
    """The prepared scene, the encoding, the unedited p [N], the selected and the top
    candidate, and the candidates to score (None: all)."""
    prepared = scene if isinstance(scene, PreparedScene) else scorer.prepare(scene)
    result = scorer.score(prepared, instruction)
    n = len(result.probs)
    selected = result.best if selected is None else int(selected)
    if not 0 <= selected < n:
        raise IndexError(f"selected candidate {selected}; the scene has {n}")
    wanted = None if candidates is None else {*candidates, selected, result.best}
    return prepared, result.encoding, result.probs, selected, result.best, wanted


@dataclass
class InstructionComparison:
    """Two instructions scored on one scene: both rankings and p's change per region."""

    a: ScoreResult
    b: ScoreResult

    @property
    def delta(self) -> np.ndarray:
        """[N]: p under b minus p under a."""
        return self.b.probs - self.a.probs

    def rankings(self) -> tuple[list[int], list[int]]:
        return self.a.ranked(), self.b.ranked()


def compare_instructions(scorer: Scorer, scene: Scene | PreparedScene, a: str | Encoding,
                         b: str | Encoding) -> InstructionComparison:
    """Score both on the same prepared scene (its regions encoded once)."""
    prepared = scene if isinstance(scene, PreparedScene) else scorer.prepare(scene)
    return InstructionComparison(scorer.score(prepared, a), scorer.score(prepared, b))


def perturbation_curves(scorer: Scorer, scene: Scene | PreparedScene,
                        instruction: str | Encoding, orders: Sequence[Sequence[int]], *,
                        kind: str, candidate: int, steps: int, insertion: bool = False,
                        word_mode: str = "mask") -> np.ndarray:
    """[orders, steps + 1] p(candidate) as the first k units of each order (words, or context
    regions other than the candidate) are deleted, k = 0 .. steps (the perturbation test of
    Chefer et al.); `insertion`: every unit starts deleted and the first k are put back. One
    `score_edits` call for all orders."""
    if kind not in ("words", "regions"):
        raise ValueError(f"kind must be 'words' or 'regions', not {kind!r}")
    if steps < 1:
        raise ValueError(f"steps is a count >= 1, not {steps}")
    prepared = scene if isinstance(scene, PreparedScene) else scorer.prepare(scene)
    encoding = scorer.encode(instruction)
    units = (set(range(len(encoding.words))) if kind == "words"
             else set(range(len(prepared.region_loc))) - {candidate})
    edits = []
    for order in orders:
        if set(order) != units or len(order) != len(units):
            raise ValueError(f"an order ranks every {kind[:-1]} once ({sorted(units)}); got "
                             f"{list(order)}")
        for k in range(steps + 1):
            first = frozenset(order[:k])
            hidden = units - first if insertion else first
            edits.append(Edit(words=hidden) if kind == "words" else Edit(regions=hidden))
    probs = score_edits(scorer, prepared, encoding, edits, word_mode=word_mode,
                        candidates=[candidate])
    return probs[:, candidate].reshape(len(orders), steps + 1)


def curve_area(curves: np.ndarray) -> np.ndarray:
    """Area under each curve [..., steps + 1] with k scaled to [0, 1] (trapezoids)."""
    return ((curves[..., 1:] + curves[..., :-1]) / 2).mean(-1)
