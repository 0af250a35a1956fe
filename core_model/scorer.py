"""The API the viewer and recordings call: p(target) for every region of a scene, in one batch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .attention import Layout
from .backbone import VisionBackbone, attached_backbone
from .batching import scene_batch
from .model import TargetDependentUniter
from .scene import Scene, SceneError, crop_regions
from .tokenizer import Encoding, InstructionTokenizer


@dataclass
class PreparedScene:
    """A scene's region inputs as tensors, made once and reused while the instruction changes."""

    scene: Scene
    regions: torch.Tensor     # [N, 3, S, S] uint8 crops or [N, D] (backbone) features
    region_loc: torch.Tensor  # [N, 7]


@dataclass
class ScoreResult:
    instruction: str
    encoding: Encoding
    probs: np.ndarray                 # [N] p(target) of every region as the candidate
    logits: np.ndarray                # [N, 2]
    labels: list[str]                 # one per sequence position
    layout: Layout
    attention: np.ndarray | None = None  # [N, layers, heads, L, L]

    def ranked(self) -> list[int]:
        return [int(i) for i in np.argsort(-self.probs, kind="stable")]

    @property
    def best(self) -> int:
        return int(np.argmax(self.probs))


def position_labels(encoding: Encoding, num_regions: int) -> list[str]:
    return list(encoding.pieces) + ["[TARGET]"] + [f"region {k}" for k in range(num_regions)]


class Scorer:
    def __init__(self, model: TargetDependentUniter, tokenizer: InstructionTokenizer, *,
                 dtype: torch.dtype = torch.float32, max_batch: int = 64,
                 meta: dict | None = None):
        self.model = model.eval().to(dtype)
        self.tokenizer = tokenizer
        self.config = model.config
        self.dtype = dtype
        self.max_batch = max_batch
        self.meta = meta or {}
        self.backbone = attached_backbone(model)

    @classmethod
    def from_checkpoint(cls, path: str | Path, dtype: torch.dtype = torch.float32,
                        backbone: str | Path | VisionBackbone | None = None, **kwargs) -> Scorer:
        """`backbone`: the vision model (or its folder) a backbone checkpoint was trained on."""
        from .checkpoint import load_checkpoint
        if backbone is not None and not isinstance(backbone, VisionBackbone):
            backbone = VisionBackbone(backbone)
        model, tokenizer, meta = load_checkpoint(path, backbone=backbone)
        scorer = cls(model, tokenizer, dtype=dtype, meta=meta, **kwargs)
        scorer.checkpoint = Path(path)
        return scorer

    @classmethod
    def default(cls, **kwargs) -> Scorer:
        """The demo model shipped inside the package."""
        from .paths import default_checkpoint
        return cls.from_checkpoint(default_checkpoint(), **kwargs)

    def prepare(self, scene: Scene) -> PreparedScene:
        if self.config.region_features == "cnn":
            if scene.image is None:
                raise SceneError("this model reads region crops (region_features='cnn'): the "
                                 "scene needs its image")
            regions = torch.from_numpy(crop_regions(scene.image, scene.boxes,
                                                    self.config.crop_size))
        elif self.backbone is not None:
            regions = torch.from_numpy(self.backbone_features(scene)).to(self.dtype)
        else:
            if scene.features is None:
                raise SceneError(f"this model reads precomputed region features "
                                 f"[N, {self.config.feature_dim}]: the scene has none")
            if scene.features.shape[1] != self.config.feature_dim:
                raise SceneError(f"scene features are {scene.features.shape[1]}-d; this model "
                                 f"reads {self.config.feature_dim}-d features")
            regions = torch.from_numpy(scene.features).to(self.dtype)
        loc = torch.from_numpy(scene.locations()).to(self.dtype)
        return PreparedScene(scene=scene, regions=regions, region_loc=loc)

    def backbone_features(self, scene: Scene) -> np.ndarray:
        """[N, C]: the scene's own when it brings the backbone's pooled features (a dataset
        computed them once per image), else pooled from its image."""
        if scene.features is not None and scene.features.shape[1] == self.backbone.dim:
            return scene.features
        if scene.image is None:
            raise SceneError(f"this model reads region features of the vision backbone "
                             f"{self.backbone.identity['name']}: the scene needs its image")
        return self.backbone.region_features(scene.image, scene.boxes)

    @torch.inference_mode()
    def score(self, scene: Scene | PreparedScene, instruction: str | Encoding,
              attention: bool = False) -> ScoreResult:
        """Every region as the target candidate, all in one forward pass (chunked by
        `max_batch` only for very large scenes)."""
        if attention and self.config.architecture != "td-uniter":
            raise ValueError(f"attention maps over [text; target; context] exist for td-uniter "
                             f"models only; this checkpoint is {self.config.architecture}")
        prepared = scene if isinstance(scene, PreparedScene) else self.prepare(scene)
        encoding = (instruction if isinstance(instruction, Encoding)
                    else self.tokenizer.encode(instruction, self.config.max_text_len))
        n = prepared.region_loc.shape[0]
        logits, maps = [], []
        for start in range(0, n, self.max_batch):
            batch = scene_batch(encoding.ids, prepared.regions, prepared.region_loc,
                                range(start, min(n, start + self.max_batch)))
            out = self.model(batch, output_attentions=attention)
            logits.append(out.logits.float())
            if attention:
                maps.append(torch.stack(out.attentions, dim=1).float())
        logit = torch.cat(logits)
        return ScoreResult(
            instruction=encoding.text, encoding=encoding,
            probs=logit.softmax(-1)[:, 1].numpy(), logits=logit.numpy(),
            labels=position_labels(encoding, n), layout=Layout(len(encoding), n),
            attention=torch.cat(maps).numpy() if attention else None)
