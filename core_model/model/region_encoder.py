"""Region features behind one interface: a CNN over each region's crop, or precomputed vectors.

The CNN is the stand-in for the paper's Faster R-CNN: trained first as a detector that names
kinds and colours (`tdu pretrain --mix rac:1`), then frozen under the transformer, the way UNITER
reads precomputed Faster R-CNN features; or trained end to end with it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig


class CropCNN(nn.Module):
    """uint8 crops [R, 3, S, S] -> features [R, feature_dim].

    One strided conv per stage with GroupNorm (no batch statistics, so eval never depends on the
    batch), global mean and max pooling, and cheap colour descriptors (mean, std, 2x2 grid mean
    per channel), because colour words are the most common attribute in fetch instructions.
    Kept small on purpose: a training step runs it on every region of ~8 images (bench/).
    """

    def __init__(self, channels: list[int], feature_dim: int):
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1, bias=False),
                       nn.GroupNorm(min(8, c_out), c_out), nn.GELU()]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.out = nn.Linear(2 * c_in + 3 * 6, feature_dim)
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1),
                             persistent=False)
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1),
                             persistent=False)

    def forward(self, crops: torch.Tensor) -> torch.Tensor:
        x = (crops.to(self.out.weight.dtype) / 255.0 - self.mean.to(self.out.weight.dtype)) \
            / self.std.to(self.out.weight.dtype)
        colour = torch.cat([x.mean((2, 3)), x.std((2, 3)),
                            F.adaptive_avg_pool2d(x, 2).flatten(1)], dim=1)
        h = self.convs(x)
        pooled = torch.cat([h.mean((2, 3)), h.amax((2, 3)), colour], dim=1)
        return self.out(pooled)


class PrecomputedFeatures(nn.Module):
    """Checks and passes through vectors such as bottom-up-attention's pool5 features."""

    def __init__(self, feature_dim: int):
        super().__init__()
        self.feature_dim = feature_dim

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        if features.ndim != 2 or features.shape[1] != self.feature_dim:
            raise ValueError(f"precomputed region features must be [R, {self.feature_dim}]; "
                             f"got {list(features.shape)}")
        return features.float() if not features.is_floating_point() else features


def build_region_encoder(config: ModelConfig) -> nn.Module:
    if config.region_features == "cnn":
        return CropCNN(config.cnn_channels, config.feature_dim)
    if config.region_features == "backbone":
        from .backbone import BackboneRegions
        return BackboneRegions(config)
    return PrecomputedFeatures(config.feature_dim)
