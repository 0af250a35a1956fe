"""Dataset mode's data: a split as `tdu eval` saw it, its predictions, and one sample's picture.

The split is rebuilt with the checkpoint's own data settings (recordings.source, the code
`tdu record` uses), so sample ids and region indices mean the same here, in the predictions
file, in recordings and in the label store. Files read: the data folder, the predictions file
and the checkpoint named on the command line; nothing the browser names.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core_model.data.dataset import MLUFIDataset
from core_model.data.scene import Scene, load_image
from core_model.scoring.predictions import Prediction, Top1, top1
from core_model.scoring.scorer import Scorer
from drawing.boxes import draw_sample, tint_regions
from drawing.legend import attention_legend, compose, legend
from recordings.labels import LabelKey
from recordings.source import compute_predictions, load_predictions, open_split
from recordings.suggest import Suggestion, suggest

from .state import Session, attention_views


@dataclass
class DataSource:
    """What every tab reads and none changes: the split, its predictions and the model."""

    data: Path
    split: str
    checkpoint: Path
    scorer: Scorer
    dataset: MLUFIDataset
    predictions: list[Prediction]

    @classmethod
    def open(cls, scorer: Scorer, checkpoint: str | Path, data: str | Path, split: str, *,
             predictions: str | Path | None = None, size: int | str | None = "paper",
             data_seed: int | None = None, features: str | Path | None = None,
             progress: bool = True) -> DataSource:
        """Rebuild the split for this checkpoint; read the predictions (checked sample by
        sample against it, SourceError otherwise) or compute them as `tdu eval` does."""
        dataset = open_split(scorer, data, split, size=None if predictions else size,
                             data_seed=data_seed, features=features, progress=progress)
        records = (load_predictions(predictions, dataset) if predictions
                   else compute_predictions(scorer, dataset, checkpoint))
        return cls(Path(data), split, Path(checkpoint), scorer, dataset, records)

    def scene(self, prediction: Prediction, image: np.ndarray | None = None) -> Scene:
        """The scene the prediction scored: the image and every detector region."""
        return self.dataset.scene(prediction.image_file, image)

    def image(self, image_file: str) -> np.ndarray:
        """One image of the split, decoded (the grid's tiles crop it)."""
        return load_image(self.dataset.records[image_file].image_path)

    def gt_boxes(self, prediction: Prediction) -> np.ndarray:
        return self.dataset.records[prediction.image_file].gt_boxes

    def key(self, prediction: Prediction) -> LabelKey:
        """The label key `tdu record` and `tdu labels` use for this failure."""
        return LabelKey.of(self.data, self.split, prediction.id, self.checkpoint)


class SampleView:
    """One tab's shown sample: its scene scored with the sample's instruction (one batch,
    attention on), the candidate the attention panel follows (the scored one unless the user
    clicks another box or ranked row), the scene's top-1 outcome and, for a failure, the
    suggested categories. A Session does the scoring, so this is the interactive mode's state
    with a sample's instruction instead of a typed one; what is read off the scores is computed
    once per sample, never with another forward pass."""

    def __init__(self, source: DataSource, session: Session):
        self.source, self.session = source, session
        self.prediction: Prediction | None = None
        self.top1: Top1 | None = None
        self.suggestions: list[Suggestion] = []

    def show(self, prediction: Prediction) -> None:
        s = self.session
        if s.loaded is None or s.loaded.name != prediction.image_file:
            s.load(self.source.scene(prediction), prediction.image_file)
        if s.result is None or s.instruction != prediction.instruction:
            s.rescore(prediction.instruction)   # a pair's two samples share one scoring
        s.pick(prediction.cand_idx)
        self.prediction = prediction
        boxes, probs = s.loaded.scene.boxes, s.result.probs
        self.top1 = top1(probs, boxes, prediction.target_box)
        self.suggestions = (suggest(prediction, boxes, probs, s.result.encoding,
                                    self.source.gt_boxes(prediction))
                            if prediction.is_failure else [])

    @property
    def candidate(self) -> int:
        return self.prediction.cand_idx

    @property
    def p(self) -> float:
        """p of the scored candidate as this page computes it (the file's is prediction.p)."""
        return float(self.session.result.probs[self.candidate])

    @property
    def mismatch(self) -> bool:
        """The page warns when its p is not the predictions file's."""
        return not self.prediction.agrees(self.p)

    @property
    def named(self) -> dict[int, str]:
        """The regions the suggestions name -> their categories ("ER/AE" when several do);
        the suggestions are recordings.suggest's, what `tdu record` suggests too."""
        out: dict[int, list[str]] = {}
        for sug in self.suggestions:
            for k in sug.regions:
                out.setdefault(k, []).append(sug.category)
        return {k: "/".join(cats) for k, cats in out.items()}

    def canvas(self) -> np.ndarray:
        """The picture: every region coloured by p (as in interactive mode, the best tagged
        BEST), the regions a suggestion names in magenta, then target green and scored
        candidate blue on top; the picked word's attention as a tint, and the legends."""
        s, ld = self.session, self.session.loaded
        picture, weights = ld.picture, None
        if s.options.word is not None:
            weights = attention_views(s.result, s.selected, s.options).word_regions
            picture = tint_regions(picture, ld.boxes, weights)
        target = np.asarray(self.prediction.target_box, np.float64) * ld.display.scale
        best = "BEST " if self.candidate in self.top1.best else ""
        tag = f"{best}r{self.candidate} p={self.prediction.p:.3f} {self.prediction.outcome}"
        drawn = draw_sample(picture, ld.boxes, s.result.probs, self.candidate, target, tag,
                            threshold=s.options.threshold, best=self.top1.best[0],
                            ringed=None if s.selected == self.candidate else s.selected,
                            named=self.named)
        return compose(drawn, legend(ld.display.height, "p(target)", marker=s.options.threshold),
                       attention_legend(ld.display.height, shown=weights is not None))
