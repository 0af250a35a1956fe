"""Region features from a vision model the user has on disk: a Hugging Face folder (ViT, DINOv2,
CLIP, ResNet, ConvNeXt...) read with transformers' Auto classes from the folder alone, never the
hub. Its last feature map is pooled over each box (RoIAlign, `pool_boxes`) and projected to the
model's feature size (`BackboneRegions`, the region encoder).

The vision model's weights are not part of a tdu checkpoint: the checkpoint records which model
it read (`VisionBackbone.identity`), and loading it with another one is refused. Frozen (the
default), each image's pooled features are computed once, when a dataset is built, as the frozen
CNN's are; with `backbone_trainable` its last stage trains and is saved in the checkpoint.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from .config import ModelConfig

DEFAULT_SIDE = 640      # longer image side the vision model reads (smaller images keep theirs)
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)
# config fields that say nothing about the network (where it came from, which library wrote it)
VOLATILE = ("transformers_version", "_name_or_path", "architectures", "torch_dtype", "dtype",
            "_attn_implementation_autoset", "output_hidden_states", "return_dict")


BACKBONE_HELP = ("a local vision model folder (Hugging Face layout: ViT, DINOv2, CLIP, ResNet...) "
                 "whose feature map, pooled per region, gives the region features")


class BackboneError(ValueError):
    """A --backbone folder that is missing, unreadable or not a vision model."""


def axis_weights(low: torch.Tensor, high: torch.Tensor, cells: int) -> torch.Tensor:
    """[R] box edges as fractions of one image side -> [R, cells]: the weight of each cell in
    the mean of `counts` bilinear samples spread evenly over the box along this side, one per
    cell the box spans (torchvision's adaptive sampling ratio); outside the map a sample takes
    the edge cell's value, as RoIAlign clamps."""
    counts = ((high - low) * cells - 1e-4).ceil().clamp(min=1)     # 1e-4: n cells, n samples
    k = torch.arange(cells, dtype=low.dtype, device=low.device) + 0.5
    share = (k[None] < counts[:, None]).to(low.dtype) / counts[:, None]
    centre = ((low[:, None] + k[None] * ((high - low) / counts)[:, None]) * cells - 0.5)
    centre = centre.clamp(0, cells - 1)
    below = centre.floor()
    frac = centre - below
    below = below.long()
    above = (below + 1).clamp(max=cells - 1)
    weights = torch.zeros(len(low), cells, dtype=low.dtype, device=low.device)
    return weights.scatter_add(1, below, share * (1 - frac)).scatter_add(1, above, share * frac)


def pool_boxes(feature_map: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """[C, h, w] map of the whole image, [R, 4] boxes (x1, y1, x2, y2 as fractions of the image)
    -> [R, C]: RoIAlign with one output bin and an adaptive sampling ratio, i.e. the mean of
    bilinear samples at the centres of a grid over the box with one sample per feature cell it
    spans. The sample grid is a product and bilinear interpolation separable, so the mean is a
    weighted sum of the map with per-row times per-column weights: no sample is materialised.
    The map covers the image evenly (cell j of w spans fractions j/w to (j+1)/w), so a box on
    the cells samples their centres, and its feature is exactly their mean."""
    c, h, w = feature_map.shape
    boxes = boxes.to(feature_map.dtype)
    rows = axis_weights(boxes[:, 1], boxes[:, 3], h)
    cols = axis_weights(boxes[:, 0], boxes[:, 2], w)
    return torch.einsum("chw,rh,rw->rc", feature_map, rows, cols)


class VisionBackbone:
    """A local vision model and what it takes to read an image with it: the input size (the
    longer side at most `side`, both sides multiples of the patch or of 32) and its own mean and
    std (preprocessor_config.json, else ImageNet's)."""

    def __init__(self, folder: str | Path, side: int = DEFAULT_SIDE):
        from transformers import AutoConfig, AutoModel
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise BackboneError(f"--backbone {self.folder}: no such folder")
        if not (self.folder / "config.json").is_file():
            raise BackboneError(f"--backbone {self.folder} has no config.json: it is not a "
                                f"Hugging Face model folder (config.json and model.safetensors)")
        try:
            config = AutoConfig.from_pretrained(self.folder, local_files_only=True)
            model = AutoModel.from_pretrained(self.folder, local_files_only=True)
        except (OSError, ValueError, KeyError) as exc:
            raise BackboneError(f"--backbone {self.folder} cannot be read by transformers: "
                                f"{str(exc).splitlines()[0]}") from exc
        model = getattr(model, "vision_model", model)        # CLIP, SigLIP: the image tower
        if getattr(model, "main_input_name", None) != "pixel_values":
            raise BackboneError(f"--backbone {self.folder} holds a {config.model_type} model, "
                                f"which does not read images")
        self.model = model.float().eval().requires_grad_(False)
        vision = getattr(config, "vision_config", config)
        self.patch = getattr(vision, "patch_size", None)
        self.dim = int(vision.hidden_sizes[-1] if getattr(vision, "hidden_sizes", None)
                       else vision.hidden_size)
        self.side = side
        values = {k: v for k, v in vision.to_dict().items() if k not in VOLATILE}
        digest = hashlib.sha256(json.dumps(values, sort_keys=True, default=str).encode())
        self.identity = {"name": self.folder.name, "model_type": vision.model_type,
                         "config_hash": digest.hexdigest()[:16], "dim": self.dim, "side": side}
        processor = self.folder / "preprocessor_config.json"
        stats = json.loads(processor.read_text()) if processor.is_file() else {}
        self.mean = torch.tensor(stats.get("image_mean", IMAGENET_MEAN)).view(3, 1, 1)
        self.std = torch.tensor(stats.get("image_std", IMAGENET_STD)).view(3, 1, 1)
        accepts = inspect.signature(type(self.model).forward).parameters
        self.call_options = ({"interpolate_pos_encoding": True}
                             if "interpolate_pos_encoding" in accepts else {})

    def input_size(self, width: int, height: int) -> tuple[int, int]:
        """(width, height) the model reads an image of this size at."""
        step = self.patch or 32
        scale = min(1.0, self.side / max(width, height))
        return tuple(max(step, round(s * scale / step) * step) for s in (width, height))

    def pixels(self, image: np.ndarray) -> torch.Tensor:
        """[H, W, 3] uint8 RGB -> [3, h, w] float32, resized and normalised."""
        w, h = self.input_size(image.shape[1], image.shape[0])
        if (w, h) != (image.shape[1], image.shape[0]):
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 255.0
        return (x - self.mean) / self.std

    def feature_map(self, pixels: torch.Tensor) -> torch.Tensor:
        """[3, h, w] -> [C, h', w']: the last hidden state, patch tokens laid out on their grid
        (the class and register tokens dropped) or a convolutional map as it is."""
        dtype = next(self.model.parameters()).dtype
        out = self.model(pixel_values=pixels[None].to(dtype), **self.call_options)
        hidden = out.last_hidden_state[0]
        if hidden.ndim == 3:
            return hidden
        rows, cols = pixels.shape[1] // self.patch, pixels.shape[2] // self.patch
        return hidden[-rows * cols:].T.reshape(hidden.shape[1], rows, cols)

    @torch.no_grad()
    def region_features(self, image: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        """[H, W, 3] uint8 image, [K, 4] pixel boxes -> [K, C] float32 pooled features."""
        fractions = np.asarray(boxes, np.float32) / np.array(
            [image.shape[1], image.shape[0]] * 2, np.float32)
        pooled = pool_boxes(self.feature_map(self.pixels(image)), torch.from_numpy(fractions))
        return pooled.float().numpy()

    def last_stage(self) -> nn.Module:
        """The last block of the deepest stack of layers or stages (a ViT's last layer, a
        ResNet's last stage): what --backbone-trainable trains."""
        stacks = [m for name, m in self.model.named_modules() if isinstance(m, nn.ModuleList)
                  and name.split(".")[-1] in ("layer", "layers", "stages") and len(m)]
        if not stacks:
            raise BackboneError(f"--backbone {self.folder}: no stack of layers or stages found "
                                f"in its {self.identity['model_type']} model to train")
        return stacks[-1][-1]


def describe(identity: dict) -> str:
    return (f"{identity['name']} ({identity['model_type']}, config {identity['config_hash']}, "
            f"{identity['dim']}-d, side {identity['side']} px)")


def same_backbone(recorded: dict, backbone: VisionBackbone) -> bool:
    """The name is where the folder lies now; the network is the rest."""
    return all(recorded.get(k) == backbone.identity[k]
               for k in ("model_type", "config_hash", "dim", "side"))


def with_backbone(config: ModelConfig, backbone: VisionBackbone,
                  trainable: bool = False) -> ModelConfig:
    """The model config that reads regions through this backbone."""
    from dataclasses import replace
    return replace(config, region_features="backbone", backbone=dict(backbone.identity),
                   backbone_trainable=trainable)


class BackboneRegions(nn.Module):
    """The region encoder over a vision backbone. Pooled features [R, C] -> [R, feature_dim]
    through a linear map; while the backbone's last stage trains, the batch brings each image's
    pixels and `regions` is [R, 5] (the region's image in the batch, then its box as fractions),
    pooled from the maps computed here. The vision model is held as a plain attribute, out of
    the state dict; only its trained stage (`stage`) is registered and saved."""

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.dim = config.backbone["dim"]
        self.trainable = config.backbone_trainable
        self.projection = nn.Linear(self.dim, config.feature_dim)
        self.backbone: VisionBackbone | None = None

    def attach(self, backbone: VisionBackbone) -> None:
        self.backbone = backbone
        if self.trainable:
            self.stage = backbone.last_stage()
            self.stage.requires_grad_(True)

    def _apply(self, fn, recurse: bool = True):
        """.to(dtype or device) moves the whole vision model, not only its registered stage."""
        if self.backbone is not None:
            self.backbone.model._apply(fn)
        return super()._apply(fn, recurse)

    def forward(self, regions: torch.Tensor, images: tuple[torch.Tensor, ...] | None = None
                ) -> torch.Tensor:
        if images is not None:
            pooled = regions.new_empty((len(regions), self.dim))
            for i, pixels in enumerate(images):
                chosen = regions[:, 0] == i
                pooled[chosen] = pool_boxes(self.backbone.feature_map(pixels).float(),
                                            regions[chosen, 1:]).to(pooled.dtype)
            regions = pooled
        if regions.ndim != 2 or regions.shape[1] != self.dim:
            raise ValueError(f"backbone region features must be [R, {self.dim}]; got "
                             f"{list(regions.shape)}")
        return self.projection(regions.to(self.projection.weight.dtype))


def open_backbone(folder: str | Path | None) -> VisionBackbone | None:
    return VisionBackbone(folder) if folder else None


def attached_backbone(model: nn.Module) -> VisionBackbone | None:
    return getattr(model.region_encoder, "backbone", None)

