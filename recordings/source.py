"""What recordings and measurements read: a checkpoint's predictions on one split and, for each
prediction, the scene `tdu eval` saw (the image, every detector region, the ground truth).

The dataset is rebuilt with the checkpoint's own data settings, as `tdu eval` does, so region
indices and sample ids mean the same in the predictions file, the recording and the labels.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core_model.data.dataset import MLUFIDataset, split_for_checkpoint
from core_model.data.scene import Scene, load_image
from core_model.scoring.evaluate import predict
from core_model.scoring.predictions import (
    Prediction,
    PredictionsError,
    predictions_of,
    read_predictions,
)
from core_model.scoring.referring import is_top1_file, read_scenes
from core_model.scoring.scorer import Scorer


class SourceError(ValueError):
    """The predictions do not belong to this checkpoint's view of the data."""


@dataclass
class Case:
    """One prediction with its scene."""

    prediction: Prediction
    scene: Scene
    gt_boxes: np.ndarray   # [M, 4] every object of the image


def open_split(scorer: Scorer, data: str | Path, split: str, *, size: int | str | None = "paper",
               data_seed: int | None = None, features: str | Path | None = None,
               progress: bool = True) -> MLUFIDataset:
    """The split as `tdu eval` builds it for this checkpoint."""
    return split_for_checkpoint(data, split, scorer.config, scorer.tokenizer, scorer.meta,
                                size=size, data_seed=data_seed, features=features,
                                progress=progress, backbone=scorer.backbone)


def compute_predictions(scorer: Scorer, dataset: MLUFIDataset, checkpoint: str | Path
                        ) -> list[Prediction]:
    """The `tdu eval` records, computed by the same code."""
    probs = predict(scorer.model, dataset, temperature=scorer.temperature)
    return predictions_of(dataset.samples, probs, dataset.split, str(checkpoint))


def load_predictions(path: str | Path, dataset: MLUFIDataset) -> list[Prediction]:
    """A `tdu eval` predictions file, checked against the dataset sample by sample."""
    try:
        records = read_predictions(path)
    except OSError as exc:
        raise SourceError(f"cannot read predictions {path}: {exc}") from exc
    except PredictionsError as exc:
        raise SourceError(f"cannot read predictions: {exc}") from exc
    by_id = {s.id: s for s in dataset.samples}
    for line, r in enumerate(records, 1):
        if r.split != dataset.split:
            raise SourceError(f"{path}:{line} is from split {r.split!r}, not "
                              f"{dataset.split!r}")
        sample = by_id.get(r.id)
        if sample is None:
            raise SourceError(f"{path}:{line}: sample {r.id} is not in {dataset.root} "
                              f"{dataset.split} (another dataset or --data-seed?)")
        if sample.cand_idx != r.cand_idx or not np.allclose(sample.cand_box, r.cand_box):
            raise SourceError(f"{path}:{line}: sample {r.id} has candidate r{r.cand_idx} "
                              f"{list(r.cand_box)} there but r{sample.cand_idx} "
                              f"{sample.cand_box} here (another detector seed?)")
    return records


def scene_logits(path: str | Path, split: str) -> dict[tuple[str, str], np.ndarray]:
    """(image file, instruction) -> [N, 2] logits of every detector region, from a `tdu eval`
    top-1 file of this split: the scene scoring a recording would otherwise repeat per failure.
    Files written before the logits were kept give none."""
    if not is_top1_file(path):
        raise SourceError(f"{path} is not a `tdu eval` top-1 file")
    try:
        scenes = read_scenes(path)
    except (OSError, ValueError) as exc:
        raise SourceError(f"cannot read the top-1 file {path}: {exc}") from exc
    return {(s.image_file, s.instruction): np.asarray(s.detector.logits, np.float32)
            for s in scenes if s.split == split and s.detector.logits is not None}


def select(predictions: list[Prediction], only: str) -> list[Prediction]:
    """'failures' (FP and FN, as in the paper's error analysis) or 'all'."""
    if only == "all":
        return list(predictions)
    if only == "failures":
        return [r for r in predictions if r.is_failure]
    raise ValueError(f"only must be 'failures' or 'all', not {only!r}")


def cases(dataset: MLUFIDataset, predictions: list[Prediction]) -> Iterator[Case]:
    """Each prediction with its scene; an image is read once for its run of predictions."""
    name, image = None, None
    for r in predictions:
        if r.image_file != name:
            name = r.image_file
            image = load_image(dataset.records[name].image_path)
        record, regions = dataset.records[name], dataset.regions[name]
        # precomputed or a backbone's pooled features: the scene scores from the dataset's own
        features = (regions.inputs if dataset.config.region_features in ("precomputed", "backbone")
                    else None)
        scene = Scene(boxes=regions.boxes, image=image, features=features,
                      width=record.width, height=record.height)
        yield Case(r, scene, record.gt_boxes)
