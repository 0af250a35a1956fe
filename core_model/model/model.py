"""Target-dependent UNITER (Ishikawa & Sugiura, 2021), the whole model in one file.

Sequence: [CLS] w1 .. wT [SEP] | target candidate | context region 1 .. N, its positions named
by `Batch.layout` (layout.py).
Token types: 0 text, 2 target, 1 context: the encoder has no positions on regions, so the type
is what tells the target candidate from the same region in the context list.
Regions arrive once per unique region of the batch (`regions`, `region_loc`) and are gathered
into each sequence by index, so a scene's N candidates share one pass of the region encoder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig
from .layout import SequenceLayout
from .region_encoder import build_region_encoder

TEXT_TYPE, CONTEXT_TYPE, TARGET_TYPE = 0, 1, 2


@dataclass
class Batch:
    """The padded batch the model takes. B sequences, T text pieces, N context slots, R regions."""

    input_ids: torch.Tensor      # [B, T] long, 0 = [PAD]
    text_mask: torch.Tensor      # [B, T] bool
    regions: torch.Tensor        # [R, 3, S, S] uint8 crops or [R, D] precomputed features
    region_loc: torch.Tensor     # [R, 7] float, [x1, y1, x2, y2, w, h, w*h] / image size
    target_index: torch.Tensor   # [B] long, index into R
    context_index: torch.Tensor  # [B, N] long, index into R (padding points at 0)
    context_mask: torch.Tensor   # [B, N] bool
    labels: torch.Tensor | None = None  # [B] long, 1 = the candidate is the target
    regions_encoded: bool = False  # `regions` already holds the (frozen) region encoder's output
    images: tuple[torch.Tensor, ...] | None = None  # a training vision backbone's inputs, one
    #                                                 [3, h, w] per image; regions then [R, 5]
    one_scene: bool = False      # every sequence has the same text and context, only the target
    #                              differs (a scene's candidates): the first layer shares work
    groups: torch.Tensor | None = None  # [B] long, the instruction group of each sequence in
    #                                     listwise training (core_model/training/listwise.py)

    def to(self, device: torch.device | str) -> Batch:
        return Batch(**{f.name: getattr(self, f.name).to(device)
                        if isinstance(getattr(self, f.name), torch.Tensor)
                        else getattr(self, f.name) for f in fields(self)})

    @property
    def size(self) -> int:
        return int(self.input_ids.shape[0])

    @property
    def layout(self) -> SequenceLayout:
        """The positions of every sequence in the batch (batch offsets: padding included)."""
        return SequenceLayout(int(self.input_ids.shape[1]), int(self.context_index.shape[1]))


@dataclass
class ModelOutput:
    logits: torch.Tensor                       # [B, 2]
    loss: torch.Tensor | None = None
    attentions: tuple[torch.Tensor, ...] | None = None  # per layer [B, heads, L, L]
    hidden: torch.Tensor | None = None         # [B, L, H] final layer
    key_mask: torch.Tensor | None = None       # [B, L] bool
    pointer: torch.Tensor | None = None        # [B, N] the pointer's attention (config.pointer)

    @property
    def probs(self) -> torch.Tensor:
        return self.logits.float().softmax(-1)[:, 1]


class Encoded(NamedTuple):
    """What `TargetDependentUniter.encode` returns (its docstring says each)."""

    hidden: torch.Tensor
    key_mask: torch.Tensor
    attentions: tuple[torch.Tensor, ...] | None
    pointer: torch.Tensor | None


class TextEmbedder(nn.Module):
    """WordPiece ids and positions, combined, normalised (UNITER's text embeddings).

    The paper concatenates the two embeddings and applies an FC layer; a linear map of
    concatenated one-hot lookups is itself a sum of two lookups, so the sum is that layer.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        dim = config.word_embedding_dim or config.hidden_size
        self.word = nn.Embedding(config.vocab_size, dim, padding_idx=0)
        self.word_projection = (nn.Linear(dim, config.hidden_size)
                                if dim != config.hidden_size else nn.Identity())
        self.position = nn.Embedding(config.max_positions, config.hidden_size)
        self.norm = nn.LayerNorm(config.hidden_size, eps=config.layer_norm_eps)
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, input_ids: torch.Tensor, type_embedding: torch.Tensor) -> torch.Tensor:
        positions = torch.arange(input_ids.shape[1], device=input_ids.device)
        x = self.word_projection(self.word(input_ids)) + self.position(positions)[None] \
            + type_embedding
        return self.dropout(self.norm(x))


def location_encoding(location: torch.Tensor, bands: int) -> torch.Tensor:
    """[R, 7] -> [R, 7 + 4 * bands]: the 7-d box, then sin and cos of its centre at frequencies
    pi * 2^k. A linear map of raw coordinates lets attention compare two regions only through
    products x_i * x_j; the sines add cos(w (x_i - x_j)), a function of their offset, which is
    what "beside", "below" and "closest to the left edge" are about."""
    if bands == 0:
        return location
    centre = torch.stack([(location[:, 0] + location[:, 2]) / 2,
                          (location[:, 1] + location[:, 3]) / 2], dim=1)
    angles = centre[:, :, None] * (math.pi * 2.0 ** torch.arange(bands, dtype=location.dtype,
                                                                  device=location.device))
    return torch.cat([location, angles.sin().flatten(1), angles.cos().flatten(1)], dim=1)


def relative_geometry(location: torch.Tensor, keys: torch.Tensor | None = None) -> torch.Tensor:
    """[B, M, 7] boxes -> [B, M, M, 9]: how box j (key) sits relative to box i (query): centre
    offset; the gap from i's right edge to j's left, from j's right edge to i's left, and the
    same below and above (positive where j lies wholly on that side); log size ratios; overlap
    as intersection over j's area. Lengths are scaled by 8, so a tenth of the image is near 1.
    `keys` [B, K, 7]: relative to these boxes instead of `location`'s own, [B, M, K, 9]."""
    keys = location if keys is None else keys
    x1, y1, x2, y2, w, h = (location[..., k] for k in range(6))
    u1, v1, u2, v2, kw, kh = (keys[..., k] for k in range(6))

    def pair(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:  # b_j - a_i
        return b[:, None, :] - a[:, :, None]

    overlap_w = (torch.minimum(x2[:, :, None], u2[:, None]) -
                 torch.maximum(x1[:, :, None], u1[:, None])).clamp(min=0)
    overlap_h = (torch.minimum(y2[:, :, None], v2[:, None]) -
                 torch.maximum(y1[:, :, None], v1[:, None])).clamp(min=0)
    eps = 1e-4

    def log(t: torch.Tensor) -> torch.Tensor:
        return t.clamp(min=eps).log()

    return torch.stack([8 * pair((x1 + x2) / 2, (u1 + u2) / 2),
                        8 * pair((y1 + y2) / 2, (v1 + v2) / 2),
                        8 * pair(x2, u1), -8 * pair(x1, u2),
                        8 * pair(y2, v1), -8 * pair(y1, v2),
                        pair(log(w), log(kw)), pair(log(h), log(kh)),
                        overlap_w * overlap_h / (kw * kh).clamp(min=eps)[:, None]], dim=-1)


class GeometryBias(nn.Module):
    """An attention logit bias between two regions, a small MLP of their relative boxes with one
    output per layer and head (as relation networks and spatial-aware VL transformers do). A
    linear box code lets attention compare two positions only through products of coordinates;
    this bias can make a head look only at regions to the right of, below or near its query,
    which "the rightmost banana" and "the cup beside the bowl" are about. Its last layer starts
    at zero, so a model grown from one without it starts out computing the same function."""

    def __init__(self, config: ModelConfig, hidden: int = 64, per_head: int = 1):
        super().__init__()
        self.num_layers, self.channels = config.num_layers, config.num_heads * per_head
        self.mlp = nn.Sequential(nn.Linear(9, hidden), nn.GELU(),
                                 nn.Linear(hidden, config.num_layers * self.channels))

    def zero_output(self) -> None:
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, region_loc: torch.Tensor, text_len: int) -> torch.Tensor:
        """[B, M, 7] boxes of the target and context tokens -> [layers, B, channels, L, L] with
        L = text_len + M (a channel per head); zero wherever a word piece is the query or the
        key."""
        return self._spread(self._pairs(region_loc), text_len)

    def of_scene(self, region_loc: torch.Tensor, order: torch.Tensor, text_len: int
                 ) -> torch.Tensor:
        """The same for a scene's candidates: [R, 7] boxes of its regions and [B, M] which
        region sits at each target and context slot. Every pair of regions goes through the MLP
        once, instead of once per candidate (N^2 per candidate is most of the cost at N=300)."""
        pairs = self._pairs(region_loc[None])[0]                     # [R, R, layers * heads]
        return self._spread(pairs[order[:, :, None], order[:, None, :]], text_len)

    def _pairs(self, region_loc: torch.Tensor) -> torch.Tensor:
        geometry = relative_geometry(region_loc.float()).to(self.mlp[0].weight.dtype)
        return self.mlp(geometry)                                    # [B, M, M, layers * heads]

    def _spread(self, pairs: torch.Tensor, text_len: int) -> torch.Tensor:
        bias = F.pad(pairs.permute(3, 0, 1, 2), (text_len, 0, text_len, 0))
        b, length = bias.shape[1], bias.shape[-1]
        return bias.view(self.num_layers, self.channels, b, length, length).transpose(1, 2)


class GeometryGates(GeometryBias):
    """More geometry patterns per head, mixed by the query token's own state, added to
    GeometryBias's. That one is the same whatever the instruction says, so a head that looks
    to the right of its query does so for "left of" and "right of" alike, and the model could
    not tell the two apart (the mirrored-relation probe in scripts/probe_direction_words.py).
    Here the target token, once it has read the words, chooses the pattern: "left of the cup"
    can look for a cup on its right. The mixing weights start at zero, so a model grown from
    one without gates starts out computing the same function."""

    def __init__(self, config: ModelConfig):
        super().__init__(config, per_head=config.geometry_gates)
        self.num_heads, self.per_head = config.num_heads, config.geometry_gates
        self.mix = nn.ModuleList(nn.Linear(config.hidden_size, self.channels)
                                 for _ in range(config.num_layers))

    def reset(self) -> None:
        """Patterns of order one (PyTorch's default init: BERT's N(0, 0.02) would make them
        ~1e-3, and with zero weights both would start too small to grow), zero weights."""
        for linear in (self.mlp[0], self.mlp[-1]):
            linear.reset_parameters()
        for mix in self.mix:
            nn.init.zeros_(mix.weight)
            nn.init.zeros_(mix.bias)

    def gated(self, layer: int, patterns: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Layer `layer`'s patterns [B, channels, L, L] and its input [B, L, H] -> the bias
        [B, heads, L, L]: per query row, its own weighting of its head's patterns."""
        b, length = x.shape[0], x.shape[1]
        weights = self.mix[layer](x).view(b, length, self.num_heads, self.per_head)
        patterns = patterns.view(b, self.num_heads, self.per_head, length, length)
        return torch.einsum("bihk,bhkij->bhij", weights.to(patterns.dtype), patterns)


class GeometryValues(nn.Module):
    """Attention that carries back, beside each region's value, where that region lies relative
    to the query: an embedding of their relative boxes, averaged with the head's weights, then
    projected per layer (relative-position values, as in Shaw et al. 2018). A bias can only
    choose where a head looks; its output still holds what the regions are, not where they
    are. With this, a target that looks at its look-alikes reads whether they lie on its left
    ("the leftmost cup"), and one that looks at the cup a relation names reads which side it is
    on ("left of the cup"). The projections start at zero, so a model grown from one without
    them starts out computing the same function."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        dims, heads = config.geometry_values, config.num_heads
        self.embed = nn.Sequential(nn.Linear(9, dims), nn.GELU())
        self.out = nn.ModuleList(nn.Linear(heads * dims, config.hidden_size)
                                 for _ in range(config.num_layers))

    def reset(self) -> None:
        """An embedding of order one (PyTorch's default init, as GeometryGates.reset says why),
        zero projections."""
        self.embed[0].reset_parameters()
        for out in self.out:
            nn.init.zeros_(out.weight)
            nn.init.zeros_(out.bias)

    def forward(self, region_loc: torch.Tensor) -> torch.Tensor:
        """[B, M, 7] boxes of the target and context tokens -> [B, M, M, dims]: key j relative
        to query i."""
        return self.embed(relative_geometry(region_loc.float()).to(self.embed[0].weight.dtype))

    def of_scene(self, region_loc: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
        """The same for a scene's candidates ([R, 7] regions, [B, M] slots), each pair once."""
        return self(region_loc[None])[0][order[:, :, None], order[:, None, :]]


class Pointer(nn.Module):
    """One more attention, from the head's token over the context slots, both as the last layer
    takes them in, kept apart from the layers' heads so that `--attention-aux` can teach it
    where to look (the objects a relation compares) without moving a head the match already
    reads for other instructions: taught on a shared head, the look-alikes of "the leftmost
    cup" drew that head on "the cup in the kitchen" too (docs/experiment-log.md). It carries
    back what it read and where that lies relative to the target (an embedding of their
    relative boxes), added to the token's input to the last layer, whose feed-forward can then
    combine it with the relation's words (after the last layer only the head's one tanh layer
    could). The projection starts at zero, so a model grown from one without it starts out
    computing the same function."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        h = config.hidden_size
        self.query, self.key, self.value = (nn.Linear(h, h) for _ in range(3))
        self.where = nn.Sequential(nn.Linear(9, config.pointer), nn.GELU())
        self.out = nn.Linear(h + config.pointer, h)

    def reset(self) -> None:
        """A box embedding of order one (as GeometryGates.reset says why), a zero projection."""
        self.where[0].reset_parameters()
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, state: torch.Tensor, context: torch.Tensor, context_mask: torch.Tensor,
                geometry: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The token's state [B, H], the context slots' states [B, N, H] and mask [B, N], where
        each lies relative to the target [B, N, 9] -> the new state [B, H], the attention
        [B, N]."""
        scores = torch.einsum("bh,bnh->bn", self.query(state), self.key(context))
        attention = (scores / math.sqrt(state.shape[-1])).float().masked_fill(
            ~context_mask, float("-inf")).softmax(-1).to(context.dtype)
        where = self.where(geometry.to(self.where[0].weight.dtype))
        read = torch.cat([torch.einsum("bn,bnh->bh", attention, self.value(context)),
                          torch.einsum("bn,bnd->bd", attention, where.to(context.dtype))], -1)
        return state + self.out(read), attention


class ImageEmbedder(nn.Module):
    """Region feature and location (7-d, with `location_bands` its centre's sines too), each
    projected and normalised, combined, projected, then the token type (context or target) added
    and normalised."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        h, eps = config.hidden_size, config.layer_norm_eps
        self.bands = config.location_bands
        self.feature = nn.Linear(config.feature_dim, h)
        self.feature_norm = nn.LayerNorm(h, eps=eps)
        self.location = nn.Linear(7 + 4 * config.location_bands, h)
        self.location_norm = nn.LayerNorm(h, eps=eps)
        self.combine = nn.Linear(h, h) if config.image_combine_projection else nn.Identity()
        self.norm = nn.LayerNorm(h, eps=eps)
        self.dropout = nn.Dropout(config.dropout)

    def project(self, features: torch.Tensor, location: torch.Tensor) -> torch.Tensor:
        """Per unique region: [R, D], [R, 7] -> [R, H], before the token type is known."""
        location = location_encoding(location, self.bands).to(self.location.weight.dtype)
        return self.combine(self.feature_norm(self.feature(features))
                            + self.location_norm(self.location(location)))

    def forward(self, projected: torch.Tensor, type_embedding: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.norm(projected + type_embedding))


class SelfAttention(nn.Module):
    """Multi-head self-attention that always computes (and can return) its probabilities."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.num_heads = config.num_heads
        self.qkv = nn.Linear(config.hidden_size, 3 * config.hidden_size)
        self.out = nn.Linear(config.hidden_size, config.hidden_size)
        self.attention_dropout = nn.Dropout(config.attention_dropout)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor, bias: torch.Tensor | None = None,
                query: int | None = None, shared_except: int | None = None,
                maps_of: torch.Tensor | None = None,
                geometry: tuple[torch.Tensor, nn.Linear] | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """`query`: attend from that position alone (keys and values from all), [B, 1, H].
        `shared_except`: the sequences equal the first but at that position, so the others are
        projected once for all. `maps_of`: return the whole maps of these sequences only (with
        `query`, their other rows are computed for the maps alone). `geometry`: the region
        pairs' embedding [B, M, M, D] and this layer's projection (GeometryValues)."""
        b, length, h = x.shape
        full_bias = bias
        if shared_except is not None:
            t = shared_except
            once, own = self.qkv(x[:1]), self.qkv(x[:, t:t + 1])
            q, k, v = torch.cat([once[:, :t].expand(b, -1, -1), own,
                                 once[:, t + 1:].expand(b, -1, -1)], 1).split(h, dim=2)
            q = q if query is None else q[:, query:query + 1]
        elif query is None:
            q, k, v = self.qkv(x).split(h, dim=2)
        else:
            w_q, w_kv = self.qkv.weight.split([h, 2 * h])
            b_q, b_kv = self.qkv.bias.split([h, 2 * h])
            q = F.linear(x[:, query:query + 1], w_q, b_q)
            k, v = F.linear(x, w_kv, b_kv).split(h, dim=2)
        if query is not None and bias is not None:
            bias = bias[:, :, query:query + 1]
        q, k, v = (self._heads(t) for t in (q, k, v))
        probs = self._probs(q, k, key_mask, bias)
        dropped = self.attention_dropout(probs)
        y = self.out((dropped @ v).transpose(1, 2).reshape(b, q.shape[2], h))
        if geometry is not None:
            y = y + self._carried(dropped, query, *geometry)
        if maps_of is not None:
            if query is None:
                probs = probs[maps_of]
            else:
                rows = self._heads(F.linear(x[maps_of], self.qkv.weight[:h], self.qkv.bias[:h]))
                probs = self._probs(rows, k[maps_of], key_mask[maps_of],
                                    None if full_bias is None else full_bias[maps_of])
        return y, probs

    @staticmethod
    def _carried(probs: torch.Tensor, query: int | None, pairs: torch.Tensor,
                 project: nn.Linear) -> torch.Tensor:
        """Each region query's head-weighted mean of the pair embedding over the region keys,
        projected; zero for word-piece queries (a word has no box)."""
        b, length, regions = probs.shape[0], probs.shape[-1], pairs.shape[1]
        text = length - regions
        if query is None:
            weights, rows = probs[:, :, text:, text:], pairs
        else:
            weights, rows = probs[:, :, :, text:], pairs[:, query - text:query - text + 1]
        carried = torch.einsum("bhij,bijd->bihd", weights, rows.to(weights.dtype))
        out = project(carried.reshape(b, carried.shape[1], -1).to(project.weight.dtype))
        return out if query is not None else F.pad(out, (0, 0, text, 0))

    def _heads(self, t: torch.Tensor) -> torch.Tensor:
        """[B, L, H] -> [B, heads, L, H / heads]."""
        return t.view(t.shape[0], t.shape[1], self.num_heads, -1).transpose(1, 2)

    def _probs(self, q: torch.Tensor, k: torch.Tensor, key_mask: torch.Tensor,
               bias: torch.Tensor | None) -> torch.Tensor:
        scores = (q @ k.transpose(-2, -1)) / math.sqrt(q.shape[-1])
        if bias is not None:
            scores = scores + bias.to(scores.dtype)
        return scores.masked_fill(~key_mask[:, None, None, :], float("-inf")).softmax(dim=-1)


class TransformerLayer(nn.Module):
    """Post-LN BERT layer: attention, residual + LN, FFN with erf-GELU, residual + LN."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        eps = config.layer_norm_eps
        self.attention = SelfAttention(config)
        self.attention_norm = nn.LayerNorm(config.hidden_size, eps=eps)
        self.ffn_in = nn.Linear(config.hidden_size, config.intermediate_size)
        self.ffn_out = nn.Linear(config.intermediate_size, config.hidden_size)
        self.ffn_norm = nn.LayerNorm(config.hidden_size, eps=eps)
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor, bias: torch.Tensor | None = None,
                query: int | None = None, shared_except: int | None = None,
                maps_of: torch.Tensor | None = None,
                geometry: tuple[torch.Tensor, nn.Linear] | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        a, probs = self.attention(x, key_mask, bias, query, shared_except, maps_of, geometry)
        if query is not None:
            x = x[:, query:query + 1]
        x = self.attention_norm(x + self.dropout(a))
        x = self.ffn_norm(x + self.dropout(self.ffn_out(F.gelu(self.ffn_in(x)))))
        return x, probs


def region_features(encoder: nn.Module, batch: Batch) -> torch.Tensor:
    """[R, D]: the encoder's output, or the batch's own when the dataset cached it."""
    if batch.regions_encoded:
        return batch.regions
    return encoder(batch.regions) if batch.images is None else encoder(batch.regions,
                                                                        batch.images)


class TargetDependentUniter(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.region_encoder = build_region_encoder(config)
        self.token_type = nn.Embedding(3, config.hidden_size)  # shared by text and regions
        self.text_embedder = TextEmbedder(config)
        self.image_embedder = ImageEmbedder(config)
        # A literal separate "Target Embedder" costs +1.6 M parameters; shared by default (§2.3).
        self.separate_target_embedder = (None if config.share_target_embedder
                                         else ImageEmbedder(config))
        self.layers = nn.ModuleList(TransformerLayer(config) for _ in range(config.num_layers))
        self.geometry_bias = GeometryBias(config) if config.geometry_bias else None
        self.geometry_gates = GeometryGates(config) if config.geometry_gates else None
        self.geometry_values = GeometryValues(config) if config.geometry_values else None
        self.pointer = Pointer(config) if config.pointer else None
        self.pooler = nn.Linear(config.hidden_size, config.hidden_size)
        self.classifier = nn.Linear(config.hidden_size, config.num_labels)
        self.apply(self._init_weights)
        if self.geometry_bias is not None:
            self.geometry_bias.zero_output()
        if self.geometry_gates is not None:
            self.geometry_gates.reset()
        if self.geometry_values is not None:
            self.geometry_values.reset()
        if self.pointer is not None:
            self.pointer.reset()

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        """UNITER/BERT init: N(0, 0.02) weights, zero biases, unit LayerNorms."""
        if isinstance(module, (nn.Linear, nn.Embedding)):
            nn.init.normal_(module.weight, std=0.02)
            if isinstance(module, nn.Linear) and module.bias is not None:
                nn.init.zeros_(module.bias)
            if isinstance(module, nn.Embedding) and module.padding_idx is not None:
                module.weight.data[module.padding_idx].zero_()
        elif isinstance(module, nn.LayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)

    def num_parameters(self, include_region_encoder: bool = False) -> int:
        """The paper's 39 M counts the transformer side only, not the region detector."""
        encoder = {id(p) for p in self.region_encoder.parameters()}
        return sum(p.numel() for p in self.parameters()
                   if include_region_encoder or id(p) not in encoder)

    def embed(self, batch: Batch, features: torch.Tensor | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
        """The input sequence [B, T + 1 + N, H] in `batch.layout` and its key mask [B, L].
        `features` [R, D] replaces the region encoder's output (pretraining masks some)."""
        types = self.token_type.weight
        text = self.text_embedder(batch.input_ids, types[TEXT_TYPE])
        if features is None:
            features = region_features(self.region_encoder, batch)
        context_projected = self.image_embedder.project(features, batch.region_loc)
        target_embedder = self.separate_target_embedder or self.image_embedder
        target_projected = (context_projected if self.separate_target_embedder is None
                            else target_embedder.project(features, batch.region_loc))
        target = target_embedder(target_projected[batch.target_index][:, None], types[TARGET_TYPE])
        context = self.image_embedder(context_projected[batch.context_index], types[CONTEXT_TYPE])
        x = torch.cat([text, target, context], dim=1)
        ones = torch.ones_like(batch.target_index, dtype=torch.bool)[:, None]
        return x, torch.cat([batch.text_mask, ones, batch.context_mask], dim=1)

    def encode(self, batch: Batch, features: torch.Tensor | None = None,
               output_attentions: bool = False, only: int | None = None,
               maps_of: torch.Tensor | None = None,
               inputs: tuple[torch.Tensor, torch.Tensor] | None = None) -> Encoded:
        """Final hidden states [B, L, H], key mask [B, L], per-layer attention (on request), the
        pointer's attention [B, N] (with `pointer`: it adds to the head's token before the last
        layer, `head_token`).
        `only`: the last layer computes that position alone, [B, 1, H]: exact for a head that
        reads one token, and it skips most of the last layer's work. `maps_of`: the attention
        returned is of these sequences only, [len, heads, L, L] per layer. `inputs`: `embed`'s
        output, made by the caller (explanations take gradients with respect to it)."""
        x, key_mask = self.embed(batch, features) if inputs is None else inputs
        layout = batch.layout
        order = torch.cat([batch.target_index[:, None], batch.context_index], dim=1)

        def geometry(module: GeometryBias | None) -> list | torch.Tensor:
            if module is None:
                return [None] * len(self.layers)
            return (module.of_scene(batch.region_loc, order, layout.text_len) if batch.one_scene
                    else module(batch.region_loc[order], layout.text_len))

        biases, patterns = geometry(self.geometry_bias), geometry(self.geometry_gates)
        values = self.geometry_values
        pairs = (None if values is None else values.of_scene(batch.region_loc, order)
                 if batch.one_scene else values(batch.region_loc[order]))
        attentions, pointed = [], None
        last = len(self.layers) - 1
        # a scene's candidates differ only at the target token until the first layer mixes it in
        shared = (layout.target if batch.one_scene and x.shape[0] > 1
                  and not self.training else None)   # dropout would make the rows differ
        for i, (layer, bias) in enumerate(zip(self.layers, biases, strict=True)):
            if self.geometry_gates is not None:
                gated = self.geometry_gates.gated(i, patterns[i], x)
                bias = gated if bias is None else bias + gated
            if i == last and self.pointer is not None:
                x, pointed = self._point(x, batch)
            x, probs = layer(x, key_mask, bias, only if i == last else None,
                             shared if i == 0 else None, maps_of,
                             None if values is None else (pairs, values.out[i]))
            if output_attentions or maps_of is not None:
                attentions.append(probs)
        return Encoded(x, key_mask, tuple(attentions) if attentions else None, pointed)

    def _point(self, x: torch.Tensor, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """The last layer's input with the pointer's read added at the head's token, and the
        pointer's attention [B, N]."""
        layout = batch.layout
        at = self.head_token(layout)
        where = relative_geometry(batch.region_loc[batch.target_index][:, None].float(),
                                  batch.region_loc[batch.context_index].float())[:, 0]
        state, attention = self.pointer(x[:, at], x[:, layout.context], batch.context_mask,
                                        where)
        return torch.cat([x[:, :at], state[:, None], x[:, at + 1:]], dim=1), attention

    def head_token(self, layout: SequenceLayout) -> int:
        """The position the head reads: [CLS], or the target token right after the text."""
        return 0 if self.config.head_source == "cls" else layout.target

    def head(self, hidden: torch.Tensor, layout: SequenceLayout) -> torch.Tensor:
        """Two-way logits from the pooled [CLS] (or the target token): the ITM head in
        pretraining, the MLU-FI classifier in fine-tuning."""
        return self.classifier(torch.tanh(self.pooler(hidden[:, self.head_token(layout)])))

    def forward(self, batch: Batch, output_attentions: bool = False,
                output_hidden: bool = False, maps_of: torch.Tensor | None = None
                ) -> ModelOutput:
        """`maps_of`: sequences whose whole attention maps to return while every sequence keeps
        the shortcuts (the viewer draws one candidate's maps of a scene it scores)."""
        layout = batch.layout
        if output_attentions or output_hidden:
            x, key_mask, attentions, pointed = self.encode(batch,
                                                           output_attentions=output_attentions)
            logits = self.head(x, layout)
        else:   # only the head's token through the last layer
            x, key_mask, attentions, pointed = self.encode(batch, only=self.head_token(layout),
                                                           maps_of=maps_of)
            logits = self.classifier(torch.tanh(self.pooler(x[:, 0])))
        loss = (F.cross_entropy(logits.float(), batch.labels)
                if batch.labels is not None else None)
        return ModelOutput(logits=logits, loss=loss, attentions=attentions,
                           hidden=x if output_hidden else None, key_mask=key_mask,
                           pointer=pointed)
