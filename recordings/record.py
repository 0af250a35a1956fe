"""Write a Rerun recording (.rrd) of a checkpoint's predictions: one `sample` step each.

Per step: the image (JPEG) with every candidate box coloured by its p for this instruction, the
target box green and the scored candidate blue (the paper's Fig. 5 convention); the instruction
with its word pieces and OOV marks; p, label and outcome; the candidate's word x region
attention for every layer and head (fp16) with its mean and rollout drawn as labelled heatmaps;
the suggested error category and, given a label store, the person's label. With `explain`, a
failure of a td-uniter model also gets why its candidate got its p (recordings/explained.py):
relevance and occlusion of its words and regions as heatmaps and a table, which the suggestion
may cite. Off by default: it makes a failure about 3x slower to record (docs/benchmarks.md).

The whole scene is scored once per (image, instruction) (one batch), so the boxes show what the
model thinks of every region, not only of the scored candidate; `tdu eval`'s top-1 pass has
already scored it, and its logits, when given, spare that pass.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
from tqdm import tqdm

from core_model.data.scene import Scene
from core_model.model.tokenizer import Encoding
from core_model.scoring.attention import word_to_regions
from core_model.scoring.predictions import Prediction
from core_model.scoring.scorer import Scorer, ScoreResult
from drawing.heatmap import heatmap
from drawing.palette import BLUE, GREEN, colours

from . import blueprint as bp
from .explained import FailureExplanation, explain_failure, occlusion_markdown, pictures
from .labels import Label, LabelKey, LabelStore
from .markdown import md
from .source import Case
from .suggest import DESCRIPTIONS, Evidence, Suggestion, suggest

THIN, THICK = -1.0, -2.5   # line radii; negative: screen points, the same at any image size
BATCH_BYTES = 8 << 20
# A heatmap's rows repeat the row above, so PNG's "up" filter alone predicts them: about twice
# as fast as libpng's adaptive choice of filter per row, and no larger (bench/bench_record.py).
# Level 9 saved 1 KB a picture for 2.5x the time.
PNG_OPTIONS = [cv2.IMWRITE_PNG_COMPRESSION, 6, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]


@dataclass(frozen=True)
class Budget:
    """The size levers: most of a sample's bytes are its JPEG."""

    jpeg_quality: int = 80
    max_side: int = 640    # images larger than this are scaled down (boxes stay in pixels)

    def __post_init__(self) -> None:
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"JPEG quality must be 1..100, not {self.jpeg_quality}")
        if self.max_side < 32:
            raise ValueError(f"max_side must be at least 32 px, not {self.max_side}")


@dataclass
class RecordSummary:
    path: Path
    samples: int
    bytes: int
    seconds: float
    mismatched: list[str]   # sample ids whose scene p differs from the predictions' p
    reused: int = 0         # scenes drawn from `tdu eval`'s logits instead of scored again

    @property
    def kb_per_sample(self) -> float:
        return self.bytes / 1000 / max(1, self.samples)


def write_recording(path: str | Path, scorer: Scorer, cases: Iterable[Case], *, total: int,
                    labels: LabelStore | None = None,
                    key: Callable[[Prediction], LabelKey] | None = None,
                    budget: Budget = Budget(),
                    name: str = "tdu failures", properties: dict | None = None,
                    explain: bool = False, progress: bool = True,
                    scored: dict[tuple[str, str], np.ndarray] | None = None) -> RecordSummary:
    """Log every case and write `path` (first to a temporary file, so a run that stops half-way
    never leaves a truncated recording under the real name). With `labels`, `key(prediction)`
    gives the LabelKey to look each sample's label up by; `explain`: explain each failure (about
    three scene scorings more per failure: relevance, and occlusion of each word and region);
    `scored`: (image file, instruction) -> the scene's logits from `tdu eval`
    (recordings/source.py `scene_logits`), drawn instead of scoring the scene again."""
    if labels is not None and key is None:
        raise ValueError("labels need a key function: prediction -> LabelKey")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    start = time.perf_counter()
    # Rows of many samples per chunk: one chunk per entity and sample would spend more bytes on
    # Arrow schemas than on small images.
    batching = rr.ChunkBatcherConfig(flush_tick=60.0, flush_num_bytes=BATCH_BYTES)
    rec = rr.RecordingStream("tdu", make_default=False, batcher_config=batching)
    rec.save(tmp, default_blueprint=bp.blueprint())
    rec.send_recording_name(name)
    if properties:
        rec.send_property("tdu", rr.AnyValues(**{k: str(v) for k, v in properties.items()}))
    mismatched, count = [], 0
    cache = SceneCache(scorer, budget, explain, scored)
    try:
        for step, case in enumerate(tqdm(cases, total=total, desc="recording", unit="sample",
                                         disable=not progress)):
            label = labels.get(key(case.prediction)) if labels is not None else None
            if not log_case(rec, step, cache, case, label):
                mismatched.append(case.prediction.id)
            count += 1
        rec.flush()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    rec.disconnect()
    tmp.replace(path)
    return RecordSummary(path, count, path.stat().st_size, time.perf_counter() - start,
                         mismatched, cache.reused)


class SceneCache:
    """What the samples of one image share: its prepared regions and JPEG, and the scores of
    each of its instructions. `cases` yields an image's samples in a run, and the samples of
    one (image, instruction) differ only in the candidate, so one scoring serves them all."""

    def __init__(self, scorer: Scorer, budget: Budget, explain: bool = False,
                 scored: dict[tuple[str, str], np.ndarray] | None = None):
        self.scorer, self.budget = scorer, budget
        # relevance and occlusion read attention over [text; target; context]
        self.explain = explain and scorer.config.architecture == "td-uniter"
        self.image_file: str | None = None
        self.scored = scored if scorer.config.architecture == "td-uniter" else None
        self.reused = 0   # scenes drawn from `scored`, their candidate alone scored here

    def enter(self, image_file: str, scene: Scene) -> None:
        if image_file != self.image_file:
            self.image_file, self.results = image_file, {}
            self.jpeg, self.scale = encode_scene_image(scene.image, self.budget)
            self.prepared = self.scorer.prepare(scene)

    def score(self, instruction: str, candidate: int) -> ScoreResult:
        """The instruction's scores; the first candidate's maps come from the same pass. With
        the scene's logits from `tdu eval`, only that candidate is scored (a check that they
        are this checkpoint's, and its maps); when it disagrees, the whole scene is."""
        if instruction not in self.results:
            logits = (self.scored or {}).get((self.image_file, instruction))
            result = (self.scorer.reuse(self.prepared, instruction, logits, candidate)
                      if logits is not None else None)
            if result is None:
                maps = [candidate] if self.scorer.config.architecture == "td-uniter" else False
                result = self.scorer.score(self.prepared, instruction, attention=maps)
            else:
                self.reused += 1
            self.results[instruction] = result
        return self.results[instruction]


def log_case(rec: rr.RecordingStream, step: int, cache: SceneCache, case: Case,
             label: Label | None) -> bool:
    """One sample step. Returns False when the scene's p for the candidate differs from the
    prediction's (e.g. the checkpoint changed since `tdu eval`)."""
    pred, scene = case.prediction, case.scene
    cand = pred.cand_idx
    cache.enter(pred.image_file, scene)
    result = cache.score(pred.instruction, cand)
    probs = result.probs
    p = float(probs[cand])
    why = (explain_failure(cache.scorer, cache.prepared, result, cand)
           if pred.is_failure and cache.explain else None)
    evidence = Evidence(why.words, why.regions) if why else None
    suggestions = (suggest(pred, scene.boxes, probs, result.encoding, case.gt_boxes,
                           evidence=evidence) if pred.is_failure else [])

    rec.set_time(bp.TIMELINE, sequence=step)
    log_scene(rec, cache, scene.boxes, probs, pred)
    rec.log(bp.INFO, rr.AnyValues(
        sample_id=pred.id, image_file=pred.image_file, cand_idx=cand, label=pred.label,
        outcome=pred.outcome, p_eval=pred.p,
        suggested=suggestions[0].category if suggestions else None,
        labelled=label.category if label else None))   # None: not logged
    rec.log(bp.INSTRUCTION, rr.TextDocument(instruction_markdown(pred, result.encoding, p),
                                            media_type=rr.MediaType.MARKDOWN))
    rec.log(bp.SUGGESTION, rr.TextDocument(category_markdown(suggestions, label, pred.is_failure),
                                           media_type=rr.MediaType.MARKDOWN))
    rec.log(bp.SCORES, rr.BarChart(probs.astype(np.float32)))
    rec.log(bp.P, rr.Scalars(p))
    rec.log(bp.LABEL, rr.Scalars(float(pred.label)))
    if cache.scorer.config.architecture == "td-uniter":
        log_attention(rec, result, cand)
    if why is not None:
        log_explanation(rec, why)
    return pred.agrees(p)


def encode_scene_image(image: np.ndarray, budget: Budget) -> tuple[bytes, float]:
    """The JPEG a step shows (at most `budget.max_side` px) and its scale to the scene's pixels."""
    h, w = image.shape[:2]
    scale = min(1.0, budget.max_side / max(h, w))
    if scale < 1.0:
        image = cv2.resize(image, (max(1, round(w * scale)), max(1, round(h * scale))),
                           interpolation=cv2.INTER_AREA)
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                            [cv2.IMWRITE_JPEG_QUALITY, budget.jpeg_quality])
    if not ok:
        raise RuntimeError("OpenCV could not JPEG-encode the image")
    return jpeg.tobytes(), scale


def log_scene(rec: rr.RecordingStream, cache: SceneCache, boxes: np.ndarray, probs: np.ndarray,
              pred: Prediction) -> None:
    rec.log(bp.IMAGE, rr.EncodedImage(contents=cache.jpeg, media_type="image/jpeg"))
    # the image's pixels -> the scene's (original) pixels, logged every step: images differ
    rec.log(bp.IMAGE, rr.Transform3D(scale=[1 / cache.scale, 1 / cache.scale, 1.0]))
    rec.log(bp.REGIONS, rr.Boxes2D(
        array=boxes, array_format=rr.Box2DFormat.XYXY, colors=colours(probs),
        labels=[f"r{k} {q:.2f}" for k, q in enumerate(probs)], show_labels=False, radii=THIN,
        draw_order=10.0))
    cand = pred.cand_idx
    # a candidate that is the target lies on it: one chip says both, or the two cover each other
    same = bool(pred.label)
    rec.log(bp.TARGET, rr.Boxes2D(array=[pred.target_box], array_format=rr.Box2DFormat.XYXY,
                                  colors=[GREEN], labels=["target"], show_labels=not same,
                                  radii=THICK, draw_order=20.0))
    rec.log(bp.CANDIDATE, rr.Boxes2D(
        array=[pred.cand_box], array_format=rr.Box2DFormat.XYXY, colors=[BLUE],
        labels=[f"r{cand}{' = target' if same else ''} p {float(probs[cand]):.2f}"],
        radii=THICK, draw_order=30.0))


def log_attention(rec: rr.RecordingStream, result: ScoreResult, cand: int) -> None:
    attn, layout = result.attention_of(cand), result.layout
    words = attn[:, :, layout.text, layout.context]
    rec.log(bp.ATTENTION, rr.Tensor(words.astype(np.float16), dim_names=bp.DIM_NAMES))
    rows = list(result.encoding.pieces)
    cols = [f"r{k}" for k in range(layout.num_regions)]
    for entity, layer in ((bp.ATTENTION_MEAN, "mean"), (bp.ATTENTION_ROLLOUT, "rollout")):
        picture = heatmap(word_to_regions(attn, layout, layer, "mean"), rows, cols,
                          highlight=cand)
        rec.log(entity, png_image(picture))


def log_explanation(rec: rr.RecordingStream, why: FailureExplanation) -> None:
    """The pictures and the table for people, the numbers as plain values for readers."""
    words, regions = pictures(why)
    rec.log(bp.EXPLAIN_WORDS, png_image(words))
    rec.log(bp.EXPLAIN_REGIONS, png_image(regions))
    rec.log(bp.OCCLUSION, rr.TextDocument(occlusion_markdown(why),
                                          media_type=rr.MediaType.MARKDOWN))
    rec.log(bp.EXPLAIN, rr.AnyValues(
        words=why.words.units, word_dp=why.words.selected_delta,
        region_dp=why.regions.selected_delta, word_relevance=why.word_relevance,
        region_relevance=why.region_relevance))


def png_image(picture: np.ndarray) -> rr.EncodedImage:
    _, png = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_RGB2BGR), PNG_OPTIONS)
    return rr.EncodedImage(contents=png.tobytes(), media_type="image/png")


def instruction_markdown(pred: Prediction, encoding: Encoding, p: float) -> str:
    """Short enough for its panel: every piece on one line, a table for the OOV words only (a
    table row per word pushed the rest of the text out of view)."""
    truth = "the target" if pred.label else "not the target"
    lines = [f"## {md(pred.instruction)}", "",
             f"**{pred.outcome}**: candidate r{pred.cand_idx} is {truth}; p = {p:.3f} "
             f"(eval: {pred.p:.3f})", "",
             f"word pieces: {' · '.join(md(x) for x in encoding.pieces[1:-1])}", ""]
    if encoding.oov_words:
        lines += ["| OOV word | word pieces | |", "|---|---|---|"]
        lines += [f"| {md(w.text)} | {' '.join(md(x) for x in w.pieces)} | "
                  f"{'**' + md('[UNK]') + '**' if w.unknown else 'split'} |"
                  for w in encoding.oov_words]
    if encoding.truncated:
        lines += ["", f"*truncated from {encoding.original_length} word pieces*"]
    lines += ["", f"sample {md(pred.id)} · image {md(pred.image_file)} · IoU with the "
              f"target {pred.iou:.2f}"]
    return "\n".join(lines)


def category_markdown(suggestions: list[Suggestion], label: Label | None, failure: bool) -> str:
    if not failure:
        lines = ["### Correct prediction: no error category"]
    else:
        first, *rest = suggestions
        lines = [f"### Suggested: {first.category} ({DESCRIPTIONS[first.category]})",
                 md(first.reason)]
        lines += [f"- also {s.category}: {md(s.reason)}" for s in rest]
    lines.append("")
    if label is None:
        lines.append("*not labelled*" if failure else "")
    else:
        lines += [f"### Labelled: {label.category} ({DESCRIPTIONS[label.category]})",
                  f"{md(label.time[:19].replace('T', ' '))} UTC"
                  + (f" by {md(label.client)}" if label.client else "")]
        if label.note:
            lines.append(f"> {md(label.note)}")
    return "\n".join(lines)

