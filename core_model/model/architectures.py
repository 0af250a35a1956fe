"""The model and its comparisons in Table II, chosen by `ModelConfig.architecture`.

- "td-uniter": Target-dependent UNITER (model.py).
- "late-fusion": ablation (ii). The target candidate goes through its own network; the
  instruction and the context regions through the transformer; they meet only at the end.
- "mtcm": an approximation of MTCM (Magassouba et al., RA-L 2019) built on tdu's region
  features: no public code exists and no ImageNet CNN is available here, so its VGG crops are
  replaced by the same region encoder the other models use (`MTCM` below says which feature
  stands for which of its inputs).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from .config import ModelConfig
from .model import (
    CONTEXT_TYPE,
    TEXT_TYPE,
    Batch,
    ModelOutput,
    TargetDependentUniter,
    region_features,
)
from .region_encoder import build_region_encoder


def mlp(sizes: list[int], dropout: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:], strict=False)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers += [nn.GELU(), nn.Dropout(dropout)]
    return nn.Sequential(*layers)


def loss_of(logits: torch.Tensor, labels: torch.Tensor | None) -> torch.Tensor | None:
    return F.cross_entropy(logits.float(), labels) if labels is not None else None


class LateFusion(TargetDependentUniter):
    """Same embedders and transformer as TD-UNITER over [text; context]; the target candidate's
    feature and location pass a separate MLP and are fused with the pooled [CLS] at the end."""

    def __init__(self, config: ModelConfig):
        super().__init__(config)
        h = config.hidden_size
        self.target_branch = mlp([config.feature_dim + 7, h, h], config.dropout)
        self.classifier = mlp([3 * h, h, config.num_labels], config.dropout)
        self.target_branch.apply(self._init_weights)
        self.classifier.apply(self._init_weights)

    def embed(self, batch: Batch, features: torch.Tensor | None = None
              ) -> tuple[torch.Tensor, torch.Tensor]:
        types = self.token_type.weight
        text = self.text_embedder(batch.input_ids, types[TEXT_TYPE])
        features = region_features(self.region_encoder, batch) if features is None \
            else features
        projected = self.image_embedder.project(features, batch.region_loc)
        context = self.image_embedder(projected[batch.context_index], types[CONTEXT_TYPE])
        return (torch.cat([text, context], dim=1),
                torch.cat([batch.text_mask, batch.context_mask], dim=1))

    def forward(self, batch: Batch, output_attentions: bool = False,
                output_hidden: bool = False) -> ModelOutput:
        features = region_features(self.region_encoder, batch)
        x, key_mask, attentions, _ = self.encode(batch, features, output_attentions)
        pooled = torch.tanh(self.pooler(x[:, 0]))
        target = self.target_branch(torch.cat([features[batch.target_index],
                                               batch.region_loc[batch.target_index]], dim=1))
        logits = self.classifier(torch.cat([pooled, target, pooled * target], dim=1))
        return ModelOutput(logits=logits, loss=loss_of(logits, batch.labels),
                           attentions=attentions, hidden=x if output_hidden else None,
                           key_mask=key_mask)


class MTCM(nn.Module):
    """Bi-LSTM over the instruction's word pieces (linguistic MLP), and a visual MLP over the
    candidate's feature x_t, the mean feature of the regions around it x_c (centres inside the
    candidate box enlarged by `surround`, as MTCM's enlarged crop) and its location x_r; a third
    MLP fuses both. No attention between words and regions: it has none to show."""

    surround = 0.05   # MTCM enlarges the box by 50 px on PFN-PIC's ~1245 px wide images

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        h, d = config.hidden_size, config.feature_dim
        dim = config.word_embedding_dim or h
        self.region_encoder = build_region_encoder(config)
        self.word = nn.Embedding(config.vocab_size, dim, padding_idx=0)
        self.lstm = nn.LSTM(dim, h // 2, num_layers=2, batch_first=True, bidirectional=True,
                            dropout=config.dropout)
        self.linguistic = mlp([4 * (h // 2), h, h], config.dropout)
        self.visual = mlp([2 * d + 7, h, h], config.dropout)
        self.fusion = mlp([2 * h, h, config.num_labels], config.dropout)

    def num_parameters(self, include_region_encoder: bool = False) -> int:
        encoder = {id(p) for p in self.region_encoder.parameters()}
        return sum(p.numel() for p in self.parameters()
                   if include_region_encoder or id(p) not in encoder)

    def forward(self, batch: Batch, output_attentions: bool = False,
                output_hidden: bool = False) -> ModelOutput:
        if output_attentions:
            raise ValueError("the MTCM baseline has no attention maps")
        lengths = batch.text_mask.sum(1).cpu()
        packed = pack_padded_sequence(self.word(batch.input_ids), lengths, batch_first=True,
                                      enforce_sorted=False)
        _, (h_n, _) = self.lstm(packed)                      # [layers * 2, B, h/2]
        language = self.linguistic(h_n.transpose(0, 1).flatten(1))
        features = region_features(self.region_encoder, batch)
        loc = batch.region_loc
        box = loc[batch.target_index, :4] + self.surround * loc.new_tensor([-1, -1, 1, 1])
        centres = (loc[:, :2] + loc[:, 2:4])[batch.context_index] / 2   # [B, N, 2]
        around = ((centres >= box[:, None, :2]) & (centres <= box[:, None, 2:])).all(-1) \
            & batch.context_mask
        weights = around.to(features.dtype)
        x_c = (features[batch.context_index] * weights[..., None]).sum(1) \
            / weights.sum(1, keepdim=True).clamp_min(1)
        vision = self.visual(torch.cat([features[batch.target_index], x_c,
                                        loc[batch.target_index]], dim=1))
        logits = self.fusion(torch.cat([language, vision], dim=1))
        return ModelOutput(logits=logits, loss=loss_of(logits, batch.labels))


ARCHITECTURES = {"td-uniter": TargetDependentUniter, "late-fusion": LateFusion, "mtcm": MTCM}


def build_model(config: ModelConfig) -> nn.Module:
    return ARCHITECTURES[config.architecture](config)
