"""Start from a published UNITER checkpoint (`tdu train --init-uniter FILE [--layers 0,1]`).

The file is a PyTorch state dict in the layout of ChenRocks/UNITER (model/model.py, layer.py):
`uniter.embeddings.*` (BERT's word, position and token-type tables and LayerNorm),
`uniter.img_embeddings.*` (img_linear, img_layer_norm, pos_linear, pos_layer_norm, LayerNorm,
mask_embedding) and `uniter.encoder.layer.N.*` (BERT layers), plus the pretraining heads.
UNITER's image embedding is LN(LN(img_linear f) + LN(pos_linear loc) + type 1), ours
LN(combine(LN(feature f) + LN(location loc)) + type): the same once `combine` is the identity.
Its token type 0 is our text type and 1 (every region) our context type; the target type, the
pooler and the head start fresh, as fine-tuning UNITER on a new task does.
"""

from __future__ import annotations

import pickle
import zipfile
from collections.abc import Sequence
from pathlib import Path

import torch

from .text_init import Copy, CopyReport, apply_copies, bert_copies

PREFIX = "uniter."
IMAGE = {"feature": "img_linear", "feature_norm": "img_layer_norm", "location": "pos_linear",
         "location_norm": "pos_layer_norm", "norm": "LayerNorm"}
EMBEDDERS = ("image_embedder", "separate_target_embedder")


class UniterInitError(ValueError):
    pass


def read_state(path: str | Path) -> dict[str, torch.Tensor]:
    """A state dict from a .pt (torch.save, read without unpickling code) or .safetensors file;
    TensorFlow-style gamma/beta names read as weight/bias, as UNITER's from_pretrained does."""
    path = Path(path)
    if not path.is_file():
        raise UniterInitError(f"--init-uniter {path}: no such file")
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file
            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
        raise UniterInitError(f"--init-uniter {path} is not a readable state dict: "
                              f"{str(exc).splitlines()[0]}") from exc
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor)
                                              for v in state.values()):
        raise UniterInitError(f"--init-uniter {path} is not a state dict (names -> tensors)")
    renamed = {}
    for key, value in state.items():
        parts = key.split(".")
        parts[-1] = {"gamma": "weight", "beta": "bias"}.get(parts[-1], parts[-1])
        renamed[".".join(parts)] = value.float()
    return renamed


def uniter_copies(model: torch.nn.Module, layers: Sequence[int]) -> list[Copy]:
    copies = bert_copies(model, PREFIX, layers, token_types=2)
    copies.append(Copy("text_embedder.word.weight",
                       (PREFIX + "embeddings.word_embeddings.weight",)))
    for embedder in EMBEDDERS:
        if getattr(model, embedder, None) is None:
            continue
        copies += [Copy(f"{embedder}.{ours}.{kind}", (f"{PREFIX}img_embeddings.{theirs}.{kind}",))
                   for ours, theirs in IMAGE.items() for kind in ("weight", "bias")]
    return copies


def apply_uniter_init(model: torch.nn.Module, path: str | Path,
                      layers: Sequence[int] | None = None) -> CopyReport:
    """Copy what fits of a UNITER state dict onto a fresh model: embeddings, and UNITER's layers
    `layers` (default 0, 1, ...) onto ours 0, 1, ...; returns the report of every key."""
    if not hasattr(model, "layers"):
        raise UniterInitError(f"--init-uniter needs a transformer; the "
                              f"{model.config.architecture} model has no layers")
    layers = list(range(len(model.layers))) if layers is None else list(layers)
    if len(layers) > len(model.layers) or not layers or min(layers) < 0:
        raise UniterInitError(f"--layers {','.join(map(str, layers))}: the model has "
                              f"{len(model.layers)} layers to fill (num_layers)")
    state = read_state(path)
    report = apply_copies(model, state, uniter_copies(model, layers))
    if not report.used:
        raise UniterInitError(f"nothing in {path} fits the model (is it UNITER's layout, "
                              f"'uniter.*' keys?): {'; '.join(report.unfit[:3])}")
    if any("img_embeddings" in line for line in report.used):
        for name in EMBEDDERS:
            combine = getattr(getattr(model, name, None), "combine", None)
            if isinstance(combine, torch.nn.Linear):
                with torch.no_grad():
                    torch.nn.init.eye_(combine.weight)
                    torch.nn.init.zeros_(combine.bias)
                report.used.append(f"(none) -> {name}.combine set to the identity: UNITER "
                                   f"adds feature and location unprojected")
    return report


def parse_layers(text: str | None) -> list[int] | None:
    """"0,1" -> [0, 1]."""
    if text is None:
        return None
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise ValueError(f"--layers wants UNITER layer numbers such as 0,1; got {text!r}") \
            from None
