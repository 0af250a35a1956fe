"""Training and evaluation data: MLU-FI samples with their regions, batched for the model.

Everything a batch needs (region crops or features, locations, word-piece ids) is computed once
when the dataset is built and kept in memory, so collating is array slicing: on two cores the
training step never waits for data (bench/bench_data.py measures it).
"""

from __future__ import annotations

import json
import sys
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..model.backbone import VisionBackbone
from ..model.batching import pad_ids, pad_index
from ..model.config import ModelConfig
from ..model.model import Batch
from ..model.tokenizer import InstructionTokenizer
from .boxes import location_features
from .formats import read_split
from .pfnpic import ImageRecord, Split
from .samples import (
    PAPER_SPLIT_SIZES,
    Sample,
    image_groups,
    image_samples,
    region_owners,
    stable_seed,
    subsample_pairs,
)
from .scene import Scene, crop_regions, load_image
from .spelling import SpellingFix


class DataConfigError(ValueError):
    """The data folder does not fit the model (e.g. no features for a precomputed-feature model)."""


@dataclass
class ImageRegions:
    boxes: np.ndarray     # [K, 4] xyxy pixels, the detector's regions
    conf: np.ndarray      # [K]
    loc: np.ndarray       # [K, 7]
    inputs: np.ndarray    # [K, 3, S, S] uint8 crops, [K, D] float32 features, or [K, 5] for a
    #                       training backbone: 0, then the box as fractions of the image
    pixels: np.ndarray | None = None  # a training backbone: the image as it reads it


def dataset_domain(root: str | Path) -> str:
    """'tabletop', 'room' or 'mixed' from a generated or merged folder's synth.json; real
    PFN-PIC is tabletop."""
    meta = Path(root) / "synth.json"
    if meta.is_file():
        return json.loads(meta.read_text()).get("domain", "tabletop")
    return "tabletop"


def paper_size(root: str | Path, split: str) -> int:
    """The paper's sample count for a split; a merged folder sums its components'."""
    domain = dataset_domain(root)
    if domain != "mixed":
        return PAPER_SPLIT_SIZES[domain][split]
    components = json.loads((Path(root) / "synth.json").read_text())["components"]
    return sum(PAPER_SPLIT_SIZES[c["domain"]][split] for c in components)


def detect_regions(record: ImageRecord, seed: int = 0, features_dir: Path | None = None,
                   feature_dim: int | None = None) -> tuple[np.ndarray, np.ndarray,
                                                        np.ndarray | None]:
    """(boxes, confidences, features or None): the precomputed detector output when a feature
    folder is given, else the simulated detector run on the ground-truth boxes."""
    if features_dir is not None:
        from .npz_features import feature_path, read_region_features
        regions = read_region_features(feature_path(features_dir, record.image_file),
                                       width=record.width, height=record.height,
                                       expected_dim=feature_dim)
        return regions.boxes, regions.conf, regions.features
    from .proposals import simulate_detections
    det = simulate_detections(record.gt_boxes, record.width, record.height,
                              seed=stable_seed(seed, "detector", record.image_file))
    return det.boxes, det.scores, None


def tokenize_all(texts: list[str], tokenizer: InstructionTokenizer, max_len: int,
               where: str) -> list[list[int]]:
    """Word-piece ids of many instructions, with one warning for all the truncated ones."""
    cache: dict[str, list[int]] = {}
    truncated = 0
    for text in texts:
        if text not in cache:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                encoding = tokenizer.tokenize(text, max_len)
            cache[text] = encoding.ids
            truncated += encoding.truncated
    if truncated:
        warnings.warn(f"{where}: {truncated} instructions longer than {max_len} word pieces "
                      f"were truncated (max_text_len)", stacklevel=3)
    return [cache[t] for t in texts]


def image_regions(record: ImageRecord, boxes: np.ndarray, conf: np.ndarray,
                  features: np.ndarray | None, config: ModelConfig,
                  backbone: VisionBackbone | None = None,
                  backbone_pixels: bool = False) -> ImageRegions:
    """What the model reads of an image's regions: crops for the CNN, the vision backbone's
    pooled features (computed here, once: the cache a frozen backbone trains on), or the given
    features. `backbone_pixels`: the image and the boxes instead, for a backbone that trains."""
    loc = location_features(boxes, record.width, record.height)
    if config.region_features != "backbone":
        inputs = (features if features is not None else
                  crop_regions(load_image(record.image_path), boxes, config.crop_size))
        return ImageRegions(boxes=boxes, conf=conf, inputs=inputs, loc=loc)
    image = load_image(record.image_path)
    if not backbone_pixels:
        return ImageRegions(boxes=boxes, conf=conf, loc=loc,
                            inputs=backbone.region_features(image, boxes))
    fractions = np.asarray(boxes, np.float32) / np.array([record.width, record.height] * 2,
                                                         np.float32)
    return ImageRegions(boxes=boxes, conf=conf, loc=loc,
                        inputs=np.pad(fractions, ((0, 0), (1, 0))),
                        pixels=backbone.pixels(image).numpy())


def context_slots(count: int, fraction: float, seed: int, image: str) -> np.ndarray:
    """Which of an image's regions are given as context: all, or a random share of them."""
    if fraction >= 1:
        return np.arange(count)
    keep = max(1, round(count * fraction))
    rng = np.random.default_rng(stable_seed(seed, "context", image))
    return np.sort(rng.choice(count, keep, replace=False))


def object_place(extra: dict) -> str | None:
    """Where a generated object lies ("tl", "shelf/2"), from its attributes; None if unknown."""
    attributes = extra.get("attributes")
    return attributes.get("place") if isinstance(attributes, dict) else None


class MLUFIDataset(torch.utils.data.Dataset):
    """One split of a PFN-PIC-layout folder as balanced MLU-FI samples.

    size: "paper" (the paper's counts for the domain), an int, or None (every sample).
    hard_negatives: the chance that a pair's negative is another object of the target's kind
    (`image_samples`); for training, so evaluation keeps the paper's uniform draw. So is
    place_swaps, the chance that it is the target under the instruction with another box named.
    groups > 0: listwise groups of that many candidates per instruction instead of pairs
    (`image_groups`, with its `noise` and `absent` chances), for training with the listwise
    loss (core_model/training/listwise.py); a batch then holds whole groups.
    context_fraction: the share of an image's regions given as context, a random subset fixed
    per image and seed; 0.5 is ablation (iii) of Table II. Random, not the most confident: the
    simulated detector ranks real objects first, so its top half keeps nearly every object and
    would drop clutter, not context.
    """

    def __init__(self, root: str | Path, split: str, config: ModelConfig,
                 tokenizer: InstructionTokenizer, *, size: int | str | None = "paper",
                 seed: int = 0, features_dir: str | Path | None = None, progress: bool = True,
                 context_fraction: float = 1.0, hard_negatives: float = 0.0,
                 place_swaps: float = 0.0, backbone: VisionBackbone | None = None,
                 backbone_pixels: bool = False, max_problems_shown: int = 10,
                 groups: int = 0, noise: float = 0.0, absent: float = 0.0,
                 absent_regions: str = "random", spelling: SpellingFix | None = None):
        self.root, self.split, self.config, self.seed = Path(root), split, config, seed
        if not 0 < context_fraction <= 1:
            raise ValueError(f"context_fraction must be in (0, 1]; got {context_fraction}")
        self.context_fraction = context_fraction
        if not 0 <= hard_negatives <= 1:
            raise ValueError(f"hard_negatives is a probability in [0, 1]; got {hard_negatives}")
        if not 0 <= place_swaps <= 1:
            raise ValueError(f"place_swaps is a probability in [0, 1]; got {place_swaps}")
        self.domain = dataset_domain(root)
        self.features_dir = Path(features_dir) if features_dir else None
        if config.region_features == "precomputed" and self.features_dir is None:
            raise DataConfigError(
                f"the model reads precomputed {config.feature_dim}-d region features; pass the "
                f"folder of per-image .npz files (--features DIR), or use a config with "
                f"region_features='cnn' (e.g. --config demo)")
        if config.region_features == "backbone" and (backbone is None or self.features_dir):
            raise DataConfigError(
                "the model reads a vision backbone's region features: pass --backbone DIR "
                "(and no --features folder; `tdu features` writes one for a 'precomputed' model)")
        loaded: Split = read_split(self.root, split)
        self.problems = loaded.problems
        for p in loaded.problems[:max_problems_shown]:
            print(f"warning: {p}", file=sys.stderr)
        if len(loaded.problems) > max_problems_shown:
            print(f"warning: ... and {len(loaded.problems) - max_problems_shown} more problems "
                  f"in {split} (tdu data check {root})", file=sys.stderr)
        if isinstance(size, str):
            size = paper_size(root, split) if size == "paper" else int(size)

        self.records = {r.image_file: r for r in loaded.records}
        detections = {name: detect_regions(r, seed, self.features_dir, config.feature_dim)
                      for name, r in self.records.items()}
        if groups == 1 or groups < 0:
            raise ValueError(f"groups is a candidate count >= 2 per instruction (0: pairs); "
                             f"got {groups}")
        self.group_size = groups
        samples: list[Sample] = []
        for name, record in self.records.items():
            boxes = detections[name][0]
            samples += (image_groups(record, boxes, seed, groups, noise, absent, absent_regions)
                        if groups else image_samples(record, boxes, seed, hard_negatives,
                                                     place_swaps))
        self.samples = subsample_pairs(samples, size, seed, split)
        if not self.samples:
            raise DataConfigError(f"{root} split {split!r} gives no samples "
                                  f"({len(self.records)} images, {len(loaded.problems)} problems)")

        used = sorted({s.image_file for s in self.samples})
        self.regions = {name: image_regions(self.records[name], *detections[name], config,
                                            backbone, backbone_pixels)
                        for name in tqdm(used, desc=f"regions {split}", disable=not progress,
                                         leave=False)}
        self.context_slots = {name: context_slots(len(r.boxes), context_fraction, seed, name)
                              for name, r in self.regions.items()}
        texts = [s.instruction for s in self.samples]
        self.mended = 0              # distinct instructions whose spelling was mended
        if spelling is not None:     # as the scorer reads them (Scorer.encode)
            mended = {t: spelling.correct(t)[0] for t in set(texts)}
            texts = [mended[t] for t in texts]
            self.mended = sum(mended[t] != t for t in mended)
        self.token_ids = tokenize_all(texts, tokenizer, config.max_text_len, f"{root} {split}")
        self.pad_id = tokenizer.pad_id
        self.regions_encoded = False

    @torch.no_grad()
    def encode_regions(self, encoder: torch.nn.Module, chunk: int = 4096) -> None:
        """Replace every crop by the frozen region encoder's feature, once: a training step then
        skips the CNN (about half its time). fp32, as the scorer computes them."""
        if self.regions_encoded:
            return
        was_training = encoder.training
        encoder.eval()
        for name, r in self.regions.items():
            crops = torch.from_numpy(r.inputs)
            features = torch.cat([encoder(crops[k:k + chunk]).float()
                                  for k in range(0, len(crops), chunk)])
            self.regions[name] = replace(r, inputs=features.numpy())
        encoder.train(was_training)
        self.regions_encoded = True

    def scene(self, image_file: str, image: np.ndarray | None = None) -> Scene:
        """The scene an image's samples are scored in: the image and every detector region
        (with their features, for a model that reads precomputed ones)."""
        record, regions = self.records[image_file], self.regions[image_file]
        features = regions.inputs if self.config.region_features == "precomputed" else None
        return Scene(boxes=regions.boxes, features=features, width=record.width,
                     height=record.height,
                     image=load_image(record.image_path) if image is None else image)

    def object_scene(self, image_file: str, image: np.ndarray | None = None) -> Scene:
        """The image with its annotated object boxes as the regions, in `record.objects`
        order (no features: a precomputed-feature model cannot score it)."""
        record = self.records[image_file]
        return Scene(boxes=record.gt_boxes, width=record.width, height=record.height,
                     image=load_image(record.image_path) if image is None else image)

    def places(self) -> list[str]:
        """The places this split's objects lie in (a bin, a shelf), where the data records them:
        generated data does, in each object's attributes; PFN-PIC does not."""
        return sorted({place for r in self.records.values() for o in r.objects
                       if (place := object_place(o.extra)) is not None})

    def place_labels(self, places: list[str]) -> tuple[np.ndarray, np.ndarray]:
        """Per sample, the index in `places` of the place its instruction names (len(places):
        it names none) and of the place of the object its candidate lies on; -1 where that is
        unknown (data without instruction info, a background region, a place outside
        `places`)."""
        index = {p: k for k, p in enumerate(places)}
        named, own = np.full(len(self), -1), np.full(len(self), -1)
        for i, (s, owner) in enumerate(zip(self.samples, self.candidate_objects(), strict=True)):
            if "location" in s.info:
                where = s.info["location"] or {}
                named[i] = (index.get(where.get("value"), -1) if where.get("type") == "place"
                            else len(places))
            if owner >= 0:
                own[i] = index.get(object_place(
                    self.records[s.image_file].objects[owner].extra), -1)
        return named, own

    def object_positions(self, image_file: str) -> dict[int, int]:
        """An object's index in its jsonl line (what samples and instruction info name) -> its
        place in the record's `objects`."""
        return {o.index: k for k, o in enumerate(self.records[image_file].objects)}

    def candidate_objects(self) -> np.ndarray:
        """[N] per sample, the place in its record's `objects` of the object its candidate lies
        on (a positive's target; a negative's region owner), -1 for background and parts."""
        owners = {name: region_owners(self.records[name], r.boxes)
                  for name, r in self.regions.items()}
        positions = {name: self.object_positions(name) for name in self.regions}
        return np.array([positions[s.image_file][s.object_index] if s.label
                         else int(owners[s.image_file][s.cand_idx]) for s in self.samples],
                        dtype=np.int64)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> int:
        return index

    def collate(self, indices: list[int]) -> Batch:
        """Regions of each image in the batch appear once; sequences index into them."""
        offsets: dict[str, int] = {}
        inputs, locs, images = [], [], []
        for i in indices:
            name = self.samples[i].image_file
            if name not in offsets:
                offsets[name] = sum(len(x) for x in locs)
                regions = self.regions[name]
                inputs.append(regions.inputs)
                locs.append(regions.loc)
                if regions.pixels is not None:  # [K, 5] rows: point them at this image
                    inputs[-1] = np.concatenate([np.full((len(regions.inputs), 1), len(images),
                                                         np.float32), regions.inputs[:, 1:]], 1)
                    images.append(torch.from_numpy(regions.pixels))
        targets, contexts = [], []
        for i in indices:
            s = self.samples[i]
            start = offsets[s.image_file]
            targets.append(start + s.cand_idx)
            contexts.append(start + self.context_slots[s.image_file])
        group_of: dict[tuple, int] = {}
        groups = [group_of.setdefault(self.samples[i].pair, len(group_of)) for i in indices]
        input_ids, text_mask = pad_ids([self.token_ids[i] for i in indices], self.pad_id)
        context_index, context_mask = pad_index(contexts)
        regions = torch.from_numpy(np.concatenate(inputs))
        return Batch(input_ids=input_ids, text_mask=text_mask, regions=regions,
                     region_loc=torch.from_numpy(np.concatenate(locs)),
                     target_index=torch.tensor(targets), context_index=context_index,
                     context_mask=context_mask,
                     labels=torch.tensor([self.samples[i].label for i in indices]),
                     regions_encoded=self.regions_encoded, images=tuple(images) or None,
                     groups=torch.tensor(groups) if self.group_size else None)

    def eval_batches(self, batch_size: int) -> Iterator[list[int]]:
        """In dataset order, which keeps an image's samples together."""
        for start in range(0, len(self), batch_size):
            yield list(range(start, min(len(self), start + batch_size)))


def training_order(dataset: MLUFIDataset, batch_size: int, epoch: int, seed: int,
                   per_image: int = 4, bucket_pool: int = 0) -> list[list[int]]:
    """The batches of one epoch, a pure function of (seed, epoch) so a resumed run replays them.

    Samples are shuffled in chunks of up to `per_image` from the same image, so a batch of 32
    covers ~8 images and the region encoder runs on ~8 images' regions rather than 32's.
    `bucket_pool` > 1: each run of that many batches is re-cut after sorting its chunks by
    context regions and word pieces, and the epoch's batches shuffled, so a batch pads little;
    the samples (all but the last partial batch's, as without) are the same.
    A grouped dataset's chunks are its groups, whole, so `batch_size` must be a multiple of
    the group size."""
    rng = np.random.default_rng(stable_seed(seed, "order", epoch))
    if dataset.group_size and batch_size % dataset.group_size:
        raise ValueError(f"batch size {batch_size} is not a multiple of the group size "
                         f"{dataset.group_size}")
    by_image: dict[str, list[int]] = {}
    for i, s in enumerate(dataset.samples):
        by_image.setdefault(s.image_file, []).append(i)
    chunks: list[list[int]] = []
    for name in sorted(by_image):
        if dataset.group_size:
            by_pair: dict[tuple, list[int]] = {}
            for i in by_image[name]:
                by_pair.setdefault(dataset.samples[i].pair, []).append(i)
            chunks += [by_pair[key] for key in sorted(by_pair)]
            continue
        idx = rng.permutation(by_image[name]).tolist()
        chunks += [idx[k:k + per_image] for k in range(0, len(idx), per_image)]
    shuffled = [chunks[c] for c in rng.permutation(len(chunks))]
    order = np.array([i for chunk in shuffled for i in chunk], dtype=np.int64)
    order = order[:len(order) - len(order) % batch_size]
    if bucket_pool > 1:
        order = bucketed(dataset, order, shuffled, batch_size * bucket_pool)
    batches = order.reshape(-1, batch_size).tolist()
    if bucket_pool > 1:
        batches = [batches[b] for b in rng.permutation(len(batches))]
    return batches


def bucketed(dataset: MLUFIDataset, order: np.ndarray, chunks: list[list[int]],
             pool: int) -> np.ndarray:
    """`order` with each run of `pool` samples sorted by its chunks' (context regions, longest
    instruction), a chunk kept together."""
    chunk_of = np.empty(len(dataset), dtype=np.int64)
    text = np.zeros(len(chunks), dtype=np.int64)
    regions = np.zeros(len(chunks), dtype=np.int64)
    for c, chunk in enumerate(chunks):
        chunk_of[chunk] = c
        text[c] = max(len(dataset.token_ids[i]) for i in chunk)
        regions[c] = len(dataset.context_slots[dataset.samples[chunk[0]].image_file])
    out = order.copy()
    for start in range(0, len(order), pool):
        c = chunk_of[order[start:start + pool]]
        out[start:start + pool] = order[start:start + pool][np.lexsort((c, text[c], regions[c]))]
    return out


def split_for_checkpoint(data: str | Path, split: str, config: ModelConfig,
                         tokenizer: InstructionTokenizer, meta: dict, *,
                         size: int | str | None = "paper", data_seed: int | None = None,
                         features: str | Path | None = None,
                         progress: bool = True,
                         backbone: VisionBackbone | None = None,
                         spelling: SpellingFix | None = None) -> MLUFIDataset:
    """The split as the checkpoint was trained on it: its data seed, features folder and
    context fraction, unless given; a backbone model's regions pooled once per image."""
    train_cfg = meta.get("extra", {}).get("train_config", {})
    seed = data_seed if data_seed is not None else train_cfg.get("data_seed", 0)
    return MLUFIDataset(data, split, config, tokenizer, size=size, seed=seed,
                        features_dir=features or train_cfg.get("features_dir"),
                        context_fraction=train_cfg.get("context_fraction", 1.0),
                        progress=progress, backbone=backbone, spelling=spelling)
