"""Reading attention maps: layer/head selection, rollout, and the word <-> region blocks.

All functions take one candidate's maps `attn` [layers, heads, L, L] (rows: queries, columns:
keys, each row a softmax over keys) plus its SequenceLayout (core_model/model/layout.py).
"""

from __future__ import annotations

import numpy as np

from ..model.layout import SequenceLayout

Layer = int | str   # an index, "mean" or "rollout"
Head = int | str    # an index or "mean"


def rollout(attn: np.ndarray, head: Head = "mean") -> np.ndarray:
    """Attention rollout (Abnar & Zuidema 2020): fuse heads, add the residual as 0.5 A + 0.5 I,
    renormalise rows, multiply from the first layer up. Returns [L, L]."""
    result = np.eye(attn.shape[-1])
    for layer in range(attn.shape[0]):
        a = _head(attn[layer], head).astype(np.float64)
        a = 0.5 * a + 0.5 * np.eye(a.shape[-1])
        a /= a.sum(-1, keepdims=True)
        result = a @ result
    return result.astype(np.float32)


def select(attn: np.ndarray, layer: Layer = "mean", head: Head = "mean") -> np.ndarray:
    """One [L, L] map: a layer (index, mean over layers, or rollout) and a head (index or mean)."""
    if layer == "rollout":
        return rollout(attn, head)
    if layer == "mean":
        return _head(attn, head, axis=1).mean(0)
    if not 0 <= int(layer) < attn.shape[0]:
        raise IndexError(f"layer {layer} out of range 0..{attn.shape[0] - 1}")
    return _head(attn[int(layer)], head)


def _head(a: np.ndarray, head: Head, axis: int = 0) -> np.ndarray:
    if head == "mean":
        return a.mean(axis)
    if not 0 <= int(head) < a.shape[axis]:
        raise IndexError(f"head {head} out of range 0..{a.shape[axis] - 1}")
    return np.take(a, int(head), axis=axis)


def word_to_regions(attn: np.ndarray, layout: SequenceLayout, layer: Layer = "mean",
                    head: Head = "mean") -> np.ndarray:
    """[text_len, num_regions]: how much each word piece (query) attends to each context region."""
    return select(attn, layer, head)[layout.text, layout.context]


def region_to_words(attn: np.ndarray, layout: SequenceLayout, layer: Layer = "mean",
                    head: Head = "mean") -> np.ndarray:
    """[num_regions, text_len]: how much each context region (query) attends to each piece."""
    return select(attn, layer, head)[layout.context, layout.text]


def target_to_words(attn: np.ndarray, layout: SequenceLayout, layer: Layer = "mean",
                    head: Head = "mean") -> np.ndarray:
    """[text_len]: the target candidate's attention over the word pieces."""
    return select(attn, layer, head)[layout.target, layout.text]
