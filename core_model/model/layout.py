"""Where each token sits in a td-uniter sequence: [text pieces; target region; context regions].

The model lays out a whole batch at the same offsets: the text padded to the batch's longest
(T pieces), the target token, then the context padded to the batch's most regions (N slots).
A sample's own pieces and regions fill the start of their spans and `text_mask` and
`context_mask` say which slots are real. So one layout serves every sequence of a batch:
positions are batch offsets, not per-sample ones, because that is how the hidden states and
attention maps are indexed. A scene's candidates share one text and one context, so their
layout has no padding at all.

Everything that reads sequence positions (the model's head and shortcuts, training and
pretraining, the scorer, the attention helpers, the viewer, the recordings) reads them here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class SequenceLayout:
    """Positions in a sequence of length text_len + 1 + num_regions."""

    text_len: int      # T: word pieces including [CLS], [SEP] and any padding
    num_regions: int   # N: context slots including any padding

    @property
    def text(self) -> slice:
        return slice(0, self.text_len)

    @property
    def target(self) -> int:
        """The target candidate's token, right after the text."""
        return self.text_len

    @property
    def context(self) -> slice:
        return slice(self.text_len + 1, self.length)

    @property
    def image(self) -> slice:
        """The region tokens: the target and the context (what the geometry bias pairs up)."""
        return slice(self.target, self.length)

    @property
    def length(self) -> int:
        return self.text_len + 1 + self.num_regions

    def region(self, k: int) -> int:
        """The position of context region k."""
        if not 0 <= k < self.num_regions:
            raise IndexError(f"context region {k} out of range 0..{self.num_regions - 1}")
        return self.text_len + 1 + k

    def labels(self, pieces: Sequence[str]) -> list[str]:
        """A name for every position: a sample's word pieces ([PAD] after them up to T),
        [TARGET], then region 0 .. N-1."""
        if len(pieces) > self.text_len:
            raise ValueError(f"{len(pieces)} word pieces do not fit a text span of "
                             f"{self.text_len}")
        return ([*pieces] + ["[PAD]"] * (self.text_len - len(pieces)) + ["[TARGET]"]
                + [f"region {k}" for k in range(self.num_regions)])
