"""Why a box won: gradient-weighted attention relevance and gradient x input for a scored scene.

Relevance follows Chefer, Gur & Wolf (ICCV 2021), "Generic Attention-model Explainability for
Interpreting Bi-Modal and Encoder-Decoder Transformers", for self-attention: R starts as the
identity and every layer, from the first up, adds mean_heads((dA * A).clamp(min=0)) @ R, where A
is the layer's attention probabilities and dA the gradient of the candidate's logit with respect
to A. The candidate's logit is the margin logit(target) - logit(other), the log-odds p is a
monotone function of at every temperature. The row of R at the head's token says how much each
position (word piece, the target, each context region) made the head's output.

Gradient x input is sum over the hidden dim of the embedded sequence times the margin's gradient
with respect to it, signed: positive where the position pushes p up, negative where it pushes it
down.

The sequences of a batch do not interact, so the margins of all candidates are summed and one
backward pass gives every candidate's gradients. The first layer's one-scene shortcut shares
the non-target tokens' projections between candidates (core_model/model/model.py), which would
pool every candidate's input gradient into the first sequence, so the batch goes without it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..model.batching import scene_batch
from ..model.layout import SequenceLayout
from ..model.model import TargetDependentUniter
from ..model.tokenizer import Encoding

METHODS = ("relevance", "grad_input")


@dataclass
class Explanation:
    """Per candidate: the relevance matrix R [L, L] and gradient x input [L], in the positions
    of `layout` (the same as the scorer's attention maps; `labels` names them)."""

    instruction: str
    encoding: Encoding
    layout: SequenceLayout
    head_token: int                   # the position the model's head reads
    candidates: list[int]
    relevance: np.ndarray             # [C, L, L]
    grad_input: np.ndarray            # [C, L]
    logits: np.ndarray                # [C, 2] of the same pass, as the scorer gives them

    @property
    def labels(self) -> list[str]:
        return self.layout.labels(self.encoding.pieces)

    def row(self, candidate: int, method: str = "relevance") -> np.ndarray:
        """[L]: every position's share in the candidate's decision."""
        i = self._index(candidate)
        if method == "relevance":
            return self.relevance[i, self.head_token]
        if method == "grad_input":
            return self.grad_input[i]
        raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")

    def pieces(self, candidate: int, method: str = "relevance") -> np.ndarray:
        """[text_len]: word piece -> relevance ([CLS] and [SEP] included)."""
        return self.row(candidate, method)[self.layout.text]

    def words(self, candidate: int, method: str = "relevance") -> np.ndarray:
        """[words]: word -> relevance, summed over the word's pieces."""
        return word_scores(self.encoding, self.pieces(candidate, method))

    def regions(self, candidate: int, method: str = "relevance") -> np.ndarray:
        """[num_regions]: context region -> relevance."""
        return self.row(candidate, method)[self.layout.context]

    def _index(self, candidate: int) -> int:
        try:
            return self.candidates.index(int(candidate))
        except ValueError:
            raise KeyError(f"candidate {candidate} was not explained; this explanation holds "
                           f"{self.candidates}") from None


def word_scores(encoding: Encoding, piece_scores: np.ndarray) -> np.ndarray:
    """[words]: per-piece scores [text_len] summed over each word's pieces."""
    if len(piece_scores) < len(encoding):
        raise ValueError(f"{len(piece_scores)} piece scores for {len(encoding)} word pieces")
    return np.array([float(np.sum(piece_scores[w.positions])) for w in encoding.words],
                    dtype=np.float32)


def explain_candidates(model: TargetDependentUniter, encoding: Encoding, regions: torch.Tensor,
                       region_loc: torch.Tensor, candidates: Sequence[int]
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Relevance [C, L, L], gradient x input [C, L] and logits [C, 2] of these candidates, one
    forward and one backward pass. `regions`: the region encoder's output [N, D]."""
    if model.training:
        raise ValueError("explanations need the model in eval mode: dropout would make them "
                         "random (call model.eval())")
    batch = dataclasses.replace(scene_batch(encoding.ids, regions, region_loc, candidates,
                                            regions_encoded=True), one_scene=False)
    layout = batch.layout
    with torch.enable_grad():
        x, key_mask = model.embed(batch)
        x = x.detach().requires_grad_(True)
        hidden, _, attentions, pointer = model.encode(batch, output_attentions=True,
                                                      inputs=(x, key_mask))
        logits = model.head(hidden, layout)
        margin = (logits[:, 1] - logits[:, 0]).float().sum()
        pointers = [] if pointer is None else [pointer]
        grads = torch.autograd.grad(margin, [x, *attentions, *pointers])
    relevance = torch.eye(layout.length).expand(len(candidates), -1, -1)
    last = len(attentions) - 1
    for i, (a, da) in enumerate(zip(attentions, grads[1:1 + len(attentions)], strict=True)):
        if i == last and pointer is not None:   # the head's token read the regions through it
            read = (grads[-1].float() * pointer.detach().float()).clamp(min=0)
            relevance = relevance.clone()
            relevance[:, model.head_token(layout)] += torch.einsum(
                "cn,cnl->cl", read, relevance[:, layout.context])
        weighted = (da.float() * a.detach().float()).clamp(min=0).mean(1)
        relevance = relevance + weighted @ relevance
    grad_input = (grads[0].float() * x.detach().float()).sum(-1)
    return relevance, grad_input, logits.detach().float()
