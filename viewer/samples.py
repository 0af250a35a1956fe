"""Dataset mode's data: a split as `tdu eval` saw it, its predictions, and one sample's picture.

The split is rebuilt with the checkpoint's own data settings (recordings.source, the code
`tdu record` uses), so sample ids and region indices mean the same here, in the predictions
file, in recordings and in the label store. Files read: the data folder, the predictions file
and the checkpoint named on the command line; nothing the browser names.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from core_model.data.dataset import MLUFIDataset
from core_model.data.scene import Scene, load_image
from core_model.scoring.predictions import Prediction
from core_model.scoring.scorer import Scorer
from recordings.labels import LabelKey
from recordings.source import compute_predictions, load_predictions, open_split
from recordings.suggest import Suggestion, suggest

from . import render
from .state import Session, attention_views

GREEN, BLUE = (40, 220, 60), (40, 110, 255)   # target, scored candidate (the paper's figures)
FAINT = (235, 235, 235)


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
        record = self.dataset.records[prediction.image_file]
        regions = self.dataset.regions[prediction.image_file]
        features = (regions.inputs if self.dataset.config.region_features == "precomputed"
                    else None)
        return Scene(boxes=regions.boxes, features=features, width=record.width,
                     height=record.height,
                     image=load_image(record.image_path) if image is None else image)

    def gt_boxes(self, prediction: Prediction) -> np.ndarray:
        return self.dataset.records[prediction.image_file].gt_boxes

    def key(self, prediction: Prediction) -> LabelKey:
        """The label key `tdu record` and `tdu labels` use for this failure."""
        return LabelKey.of(self.data, self.split, prediction.id, self.checkpoint)


class SampleView:
    """One tab's shown sample: its scene scored with the sample's instruction (one batch,
    attention on) and the candidate the attention panel follows (the scored one unless the
    user clicks another box). A Session does the scoring, so this is the interactive mode's
    state with a sample's instruction instead of a typed one."""

    def __init__(self, source: DataSource, session: Session):
        self.source, self.session = source, session
        self.prediction: Prediction | None = None

    def show(self, prediction: Prediction) -> None:
        s = self.session
        if s.loaded is None or s.loaded.name != prediction.image_file:
            s.load(self.source.scene(prediction), prediction.image_file)
        if s.result is None or s.instruction != prediction.instruction:
            s.rescore(prediction.instruction)   # a pair's two samples share one scoring
        s.pick(prediction.cand_idx)
        self.prediction = prediction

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

    def suggestions(self) -> list[Suggestion]:
        """recordings.suggest on the scored scene: what `tdu record` suggests for it too."""
        scene, result = self.session.loaded.scene, self.session.result
        return suggest(self.prediction, scene.boxes, result.probs, result.encoding,
                       self.source.gt_boxes(self.prediction))

    def canvas(self) -> np.ndarray:
        """The picture: target green, scored candidate blue, other regions faint, the picked
        word's attention as a tint, and the attention legend (blank without a word)."""
        s, ld = self.session, self.session.loaded
        picture, weights = ld.picture, None
        if s.options.word is not None:
            weights = attention_views(s.result, s.selected, s.options).word_regions
            picture = render.tint_regions(picture, ld.boxes, weights)
        target = np.asarray(self.prediction.target_box, np.float64) * ld.display.scale
        tag = f"r{self.candidate} p={self.prediction.p:.3f} {self.prediction.outcome}"
        drawn = draw_sample(picture, ld.boxes, self.candidate, target, tag,
                            ringed=None if s.selected == self.candidate else s.selected)
        attn = render.legend(ld.display.height, "attn", render.INFERNO, top_label="max")
        if weights is None:
            attn[:] = 255
        return render.compose(drawn, attn)


def draw_sample(image: np.ndarray, boxes: np.ndarray, candidate: int, target: np.ndarray,
                tag: str, ringed: int | None = None) -> np.ndarray:
    """Regions (display pixels) as faint outlines, the target box green and thick, the
    candidate blue on top of it (so a correct candidate shows as blue inside green), and a
    white ring round `ringed`, the region whose attention is shown when it is another."""
    s = max(image.shape[:2]) / 800
    thick, font = max(2, round(3 * s)), 0.45 * s
    faint = image.copy()
    for k, box in enumerate(np.round(boxes).astype(int)):
        if k != candidate:
            cv2.rectangle(faint, tuple(box[:2]), tuple(box[2:]), FAINT, 1)
    out = cv2.addWeighted(faint, 0.5, image, 0.5, 0)
    if ringed is not None:
        x1, y1, x2, y2 = np.round(boxes[ringed]).astype(int)
        pad = thick
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (0, 0, 0), thick + 2)
        cv2.rectangle(out, (x1 - pad, y1 - pad), (x2 + pad, y2 + pad), (255, 255, 255), 1)
    t = np.round(target).astype(int)
    cv2.rectangle(out, tuple(t[:2]), tuple(t[2:]), GREEN, thick * 2)
    c = np.round(boxes[candidate]).astype(int)
    cv2.rectangle(out, tuple(c[:2]), tuple(c[2:]), BLUE, thick)
    _tag(out, "target", (int(t[0]), int(t[3])), GREEN, font, below=True)
    _tag(out, tag, (int(c[0]), int(c[1])), BLUE, font, below=False)
    return out


def _tag(img: np.ndarray, text: str, corner: tuple[int, int], colour: tuple[int, ...],
         scale: float, below: bool) -> None:
    """A filled label at a box corner: above its top edge, or below its bottom edge, moved
    inside the image when it would fall off."""
    (tw, th), base = cv2.getTextSize(text, render.FONT, scale, 1)
    h = th + base + 4
    x = min(max(corner[0], 0), max(img.shape[1] - tw - 4, 0))
    y = corner[1] + 2 if below else corner[1] - h - 2
    y = min(max(y, 0), img.shape[0] - h)
    cv2.rectangle(img, (x, y), (x + tw + 4, y + h), colour, -1)
    cv2.putText(img, text, (x + 2, y + th + 2), render.FONT, scale, (255, 255, 255), 1,
                cv2.LINE_AA)
