"""The API the viewer and recordings call: p(target) for every region of a scene, in one batch."""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data.scene import Scene, SceneError, crop_regions
from ..data.spelling import SpellingFix
from ..model.backbone import VisionBackbone, attached_backbone
from ..model.batching import scene_batch
from ..model.checkpoint import temperature_of
from ..model.layout import SequenceLayout
from ..model.model import TargetDependentUniter
from ..model.tokenizer import Encoding, InstructionTokenizer
from .calibration import margins, probabilities
from .explain import Explanation, explain_candidates
from .predictions import P_TOLERANCE

# Activations a forward may hold at once, per chunk of candidates: 300 regions (the most a
# Scene takes) score in a few hundred MB instead of one batch of several GB.
MEMORY_BUDGET_BYTES = 256 * 2**20


@dataclass
class PreparedScene:
    """A scene's region inputs as tensors, made once and reused while the instruction changes."""

    scene: Scene
    regions: torch.Tensor     # [N, D] the region encoder's output, computed once per scene
    region_loc: torch.Tensor  # [N, 7]


@dataclass
class ScoreResult:
    instruction: str
    encoding: Encoding
    probs: np.ndarray                 # [N] p(target) of every region: softmax(logits / T)
    logits: np.ndarray                # [N, 2] as the model gives them, before the temperature
    layout: SequenceLayout            # every candidate's sequence: the scene_batch layout
    attention: np.ndarray | None = None  # [N, layers, heads, L, L], with attention=True
    maps: dict[int, np.ndarray] = field(default_factory=dict)  # candidate -> [layers, heads, L, L]
    compute_maps: Callable[[list[int]], dict[int, np.ndarray]] | None = field(default=None,
                                                                              repr=False)

    def attention_of(self, candidate: int) -> np.ndarray:
        """One candidate's maps [layers, heads, L, L], computed on first request (its sequence
        once more through the model) when the scoring pass did not keep them."""
        if self.attention is not None:
            return self.attention[candidate]
        if candidate not in self.maps:
            if self.compute_maps is None:
                raise ValueError("this result was scored without attention maps")
            self.maps.update(self.compute_maps([candidate]))
        return self.maps[candidate]

    @property
    def labels(self) -> list[str]:
        """A name for every sequence position: word pieces, [TARGET], region k."""
        return self.layout.labels(self.encoding.pieces)

    def ranked(self) -> list[int]:
        """Candidates by p, best first, ordered by the logit margin p is monotone in: the same
        at every temperature, and p's that round to 1 keep the model's order."""
        return [int(i) for i in np.argsort(-margins(self.logits), kind="stable")]

    @property
    def best(self) -> int:
        return self.ranked()[0]


class Scorer:
    def __init__(self, model: TargetDependentUniter, tokenizer: InstructionTokenizer, *,
                 dtype: torch.dtype = torch.float32, max_batch: int = 64,
                 meta: dict | None = None, spelling: SpellingFix | None = None):
        """`spelling`: mend typos before reading an instruction (core_model/data/spelling.py)."""
        self.model = model.eval().to(dtype)
        self.spelling = spelling
        self.tokenizer = tokenizer
        self.config = model.config
        self.dtype = dtype
        self.max_batch = max_batch
        self.meta = meta or {}
        self.temperature = temperature_of(self.meta)   # 1 unless `tdu calibrate` fitted one
        self.backbone = attached_backbone(model)

    @classmethod
    def from_checkpoint(cls, path: str | Path, dtype: torch.dtype = torch.float32,
                        backbone: str | Path | VisionBackbone | None = None,
                        spelling: bool = True, **kwargs) -> Scorer:
        """`path`: a checkpoint or a run folder (its best/). `backbone`: the vision model (or
        its folder) a backbone checkpoint was trained on. `spelling`: mend typos with the
        checkpoint's lexicon, when it has one."""
        from ..model.checkpoint import load_checkpoint, resolve_checkpoint
        if backbone is not None and not isinstance(backbone, VisionBackbone):
            backbone = VisionBackbone(backbone)
        folder = resolve_checkpoint(path)
        model, tokenizer, meta = load_checkpoint(folder, backbone=backbone)
        fix = SpellingFix.of_checkpoint(folder, tokenizer.whole_words()) if spelling else None
        scorer = cls(model, tokenizer, dtype=dtype, meta=meta, spelling=fix, **kwargs)
        scorer.checkpoint = folder
        return scorer

    @classmethod
    def default(cls, **kwargs) -> Scorer:
        """The demo model shipped inside the package."""
        from ..model.paths import default_checkpoint
        return cls.from_checkpoint(default_checkpoint(), **kwargs)

    @torch.no_grad()  # not inference_mode: callers may feed these features to a model in training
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
        features = torch.cat([self.model.region_encoder(regions[i:i + self.max_batch])
                              for i in range(0, len(regions), self.max_batch)])
        return PreparedScene(scene=scene, regions=features, region_loc=loc)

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
              attention: bool | Collection[int] = False) -> ScoreResult:
        """p(target) of every region as the candidate, in chunks whose activations fit
        MEMORY_BUDGET_BYTES. `attention`: True keeps every candidate's maps (refused when they
        would not fit the budget), a collection of candidates keeps only theirs (what the
        viewer and recordings draw), False none; `result.attention_of(k)` fetches more."""
        if attention is not False and self.config.architecture != "td-uniter":
            raise ValueError(f"attention maps over [text; target; context] exist for td-uniter "
                             f"models only; this checkpoint is {self.config.architecture}")
        prepared = scene if isinstance(scene, PreparedScene) else self.prepare(scene)
        encoding = self.encode(instruction)
        n = prepared.region_loc.shape[0]
        layout = SequenceLayout(text_len=len(encoding), num_regions=n)
        chunk = self.chunk_size(layout.length)
        if attention is True and self._map_bytes(layout.length) * n > MEMORY_BUDGET_BYTES:
            raise ValueError(f"the attention maps of all {n} candidates would take "
                             f"{self._map_bytes(layout.length) * n / 2**30:.1f} GiB; ask for the "
                             f"candidates you need (attention=[k, ...])")
        wanted = [] if isinstance(attention, bool) else sorted({int(k) for k in attention})
        if any(not 0 <= k < n for k in wanted):
            raise IndexError(f"attention asked for candidates {wanted}; the scene has {n}")
        logits, full, maps = [], [], {}
        for start in range(0, n, chunk):
            rows = range(start, min(n, start + chunk))
            here = [k for k in wanted if k in rows]   # their maps come from this same pass
            out = self._forward(prepared, encoding, rows, attention is True,
                                torch.tensor([k - start for k in here]) if here else None)
            logits.append(out.logits.float())
            if attention is True:
                full.append(torch.stack(out.attentions, dim=1).float())
            elif here:
                maps.update(zip(here, torch.stack(out.attentions, dim=1).float().numpy(),
                                strict=True))
        logit = torch.cat(logits)

        return self._result(prepared, encoding, logit.numpy(), layout, maps,
                            torch.cat(full).numpy() if attention is True else None)

    def _result(self, prepared: PreparedScene, encoding: Encoding, logits: np.ndarray,
                layout: SequenceLayout, maps: dict[int, np.ndarray],
                attention: np.ndarray | None = None) -> ScoreResult:
        return ScoreResult(
            instruction=encoding.typed or encoding.text, encoding=encoding,
            probs=probabilities(logits, self.temperature), logits=logits, layout=layout,
            attention=attention, maps=maps,
            compute_maps=((lambda ks: self.candidates(prepared, encoding, ks)[1])
                          if self.config.architecture == "td-uniter" else None))

    @torch.inference_mode()
    def candidates(self, prepared: PreparedScene, instruction: str | Encoding,
                   candidates: list[int]) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """These candidates' logits [k, 2] and maps [layers, heads, L, L], their sequences
        alone through the model (every region still their context)."""
        encoding = self.encode(instruction)
        out = self._forward(prepared, encoding, candidates, False, torch.arange(len(candidates)))
        stacked = torch.stack(out.attentions, dim=1).float().numpy()
        return out.logits.float().numpy(), dict(zip(candidates, stacked, strict=True))

    def reuse(self, prepared: PreparedScene, instruction: str | Encoding, logits: np.ndarray,
              check: int) -> ScoreResult | None:
        """A ScoreResult from a scene's logits scored before (`tdu eval`'s top-1 pass keeps
        them), checked by scoring candidate `check` alone, whose maps it keeps. None when that
        candidate's p differs (another checkpoint made them) or the region count does."""
        encoding = self.encode(instruction)
        logits = np.asarray(logits, np.float32)
        n = prepared.region_loc.shape[0]
        if logits.shape != (n, 2) or not 0 <= check < n:
            return None
        own, maps = self.candidates(prepared, encoding, [check])
        fresh, stored = probabilities(np.concatenate([own, logits[check:check + 1]]),
                                      self.temperature)
        if abs(fresh - stored) > P_TOLERANCE:
            return None
        return self._result(prepared, encoding, logits, SequenceLayout(len(encoding), n), maps)

    def explain(self, scene: Scene | PreparedScene, instruction: str | Encoding,
                candidates: Collection[int] | None = None) -> Explanation:
        """Relevance and gradient x input (core_model/scoring/explain.py) of these candidates
        (None: every region), each chunk in one forward and one backward pass. A sibling of
        `score`, so scoring keeps its inference-mode path."""
        if self.config.architecture != "td-uniter":
            raise ValueError(f"explanations read attention over [text; target; context], which "
                             f"td-uniter models have; this checkpoint is "
                             f"{self.config.architecture}")
        prepared = scene if isinstance(scene, PreparedScene) else self.prepare(scene)
        encoding = self.encode(instruction)
        n = prepared.region_loc.shape[0]
        wanted = list(range(n)) if candidates is None else sorted({int(k) for k in candidates})
        if not wanted or any(not 0 <= k < n for k in wanted):
            raise IndexError(f"explain asked for candidates {wanted}; the scene has {n}")
        layout = SequenceLayout(text_len=len(encoding), num_regions=n)
        if 4 * layout.length ** 2 * len(wanted) > MEMORY_BUDGET_BYTES:
            raise ValueError(f"the relevance matrices of {len(wanted)} candidates would take "
                             f"{4 * layout.length ** 2 * len(wanted) / 2**30:.1f} GiB; ask for "
                             f"the candidates you need (candidates=[k, ...])")
        # the backward keeps every layer's activations, not one layer's as a forward does
        chunk = max(1, self.chunk_size(layout.length) // (self.config.num_layers + 1))
        parts = [explain_candidates(self.model, encoding, prepared.regions, prepared.region_loc,
                                    wanted[i:i + chunk]) for i in range(0, len(wanted), chunk)]
        relevance, grad_input, logits = (torch.cat(t).numpy() for t in zip(*parts, strict=True))
        return Explanation(instruction=encoding.text, encoding=encoding, layout=layout,
                           head_token=self.model.head_token(layout), candidates=wanted,
                           relevance=relevance, grad_input=grad_input, logits=logits)

    def encode(self, instruction: str | Encoding) -> Encoding:
        """The instruction as the model reads it: typos mended (when the scorer has a
        lexicon), tokenized, truncated, checked readable."""
        if isinstance(instruction, Encoding):
            return instruction
        text, changes = ((instruction, []) if self.spelling is None
                         or not isinstance(instruction, str)
                         else self.spelling.correct(instruction))
        encoding = self.tokenizer.check_readable(
            self.tokenizer.tokenize(text, self.config.max_text_len))
        if changes:
            encoding.typed, encoding.corrections = instruction, changes
        return encoding

    def _forward(self, prepared: PreparedScene, encoding: Encoding, candidates,
                 attention: bool, maps_of: torch.Tensor | None = None):
        batch = scene_batch(encoding.ids, prepared.regions, prepared.region_loc, candidates,
                            regions_encoded=True)
        if maps_of is not None:
            return self.model(batch, maps_of=maps_of)
        return self.model(batch, output_attentions=attention)

    def chunk_size(self, length: int) -> int:
        """Candidates per forward: as many as fit the memory budget, at most `max_batch`."""
        c = self.config
        width = 6 * c.hidden_size + 2 * c.intermediate_size
        # scores and probabilities, the geometry biases of every layer (and their gather), and
        # the relative boxes that the geometry values carry
        square = length * (c.num_heads * (2 + (2 * c.num_layers if c.geometry_bias else 0)
                                          + 2 * c.num_layers * c.geometry_gates)
                           + 2 * c.geometry_values)
        per_sequence = 4 * length * (width + square)
        return int(max(1, min(self.max_batch, MEMORY_BUDGET_BYTES // per_sequence)))

    def _map_bytes(self, length: int) -> int:
        return 4 * self.config.num_layers * self.config.num_heads * length * length
