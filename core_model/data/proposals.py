"""Region lists for images without precomputed detector output.

`simulate_detections` turns ground-truth boxes into what a Faster R-CNN would give (jittered,
merged, missed, duplicated boxes and background false positives), so the paper's IoU rules for
building samples have realistic material. `propose_regions` finds object-like regions in any
image with OpenCV alone; the headless wheel has no ximgproc, so the selective-search grouping
it relies on is written out here, and its ranking is a small additive model fitted on
generated scenes.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .boxes import clip_boxes, iou_matrix

SIM_MIN_SIDE = 2.0   # px; thinner simulated boxes are dropped


@dataclass
class Detections:
    boxes: np.ndarray      # [K, 4] float32 xyxy pixels, inside the image
    scores: np.ndarray     # [K] float32 confidences, descending
    kinds: list[str]       # what made each box: object, loose, duplicate, merged, background,
                           # or proposal (the OpenCV proposer)

    def __len__(self) -> int:
        return len(self.boxes)


@dataclass(frozen=True)
class DetectorSim:
    """How the simulated detector errs. Defaults give ~90 % of objects a box with IoU > 0.7
    and put about a third of the boxes in the 0.3-0.7 band (docs/benchmarks.md)."""
    miss_rate: float = 0.05          # objects with no tight box at all
    centre_jitter: float = 0.05      # std of the centre shift, as a fraction of the box side
    scale_jitter: float = 0.09       # std of log width and log height
    loose_per_object: float = 0.6    # Poisson mean of part / oversized boxes per object
    duplicate_rate: float = 0.08     # a second, lower-scored copy of a tight box
    merge_rate: float = 0.25         # neighbouring pairs that also get one box around both
    background_mean: float = 3.0     # Poisson mean of false positives on the background
    min_boxes: int = 10              # UNITER keeps at least 10 boxes: pad with background
    max_boxes: int = 100


def simulate_detections(gt_boxes: np.ndarray, width: int, height: int, *, seed: int = 0,
                        sim: DetectorSim = DetectorSim()) -> Detections:
    """A detector's output for an image whose object boxes are known; deterministic in `seed`
    (derive it from the image name so each image has its own, stable detections)."""
    rng = np.random.default_rng(seed)
    gt = np.asarray(gt_boxes, np.float64).reshape(-1, 4)
    boxes: list[np.ndarray] = []
    scores: list[float] = []
    kinds: list[str] = []

    def add(box: np.ndarray, score: float, kind: str) -> None:
        box = clip_boxes(box[None], width, height)[0]
        if box[2] - box[0] >= SIM_MIN_SIDE and box[3] - box[1] >= SIM_MIN_SIDE:
            boxes.append(box)
            scores.append(float(np.clip(score, 0.01, 0.999)))
            kinds.append(kind)

    for g in gt:
        if rng.random() >= sim.miss_rate:
            tight = _jitter(g, sim.centre_jitter, sim.scale_jitter, rng)
            score = rng.beta(8, 2)
            add(tight, score, "object")
            if rng.random() < sim.duplicate_rate:
                add(_jitter(g, sim.centre_jitter, sim.scale_jitter, rng),
                    score * rng.uniform(0.5, 0.9), "duplicate")
        for _ in range(rng.poisson(sim.loose_per_object)):
            add(_loose(g, rng), rng.beta(3, 4), "loose")
    for i, j in _neighbours(gt):
        if rng.random() < sim.merge_rate:
            union = np.r_[np.minimum(gt[i, :2], gt[j, :2]), np.maximum(gt[i, 2:], gt[j, 2:])]
            add(_jitter(union, 0.02, 0.04, rng), rng.beta(3, 3), "merged")
    n_background = max(rng.poisson(sim.background_mean), sim.min_boxes - len(boxes))
    for box in _background(gt, width, height, n_background, rng):
        add(box, rng.beta(1.5, 6), "background")

    order = np.argsort(-np.array(scores), kind="stable")[:sim.max_boxes]
    return Detections(np.array(boxes, np.float32).reshape(-1, 4)[order],
                      np.array(scores, np.float32)[order], [kinds[i] for i in order])


def _jitter(box: np.ndarray, centre: float, scale: float, rng: np.random.Generator) -> np.ndarray:
    w, h = box[2] - box[0], box[3] - box[1]
    cx = (box[0] + box[2]) / 2 + rng.normal(0, centre) * w
    cy = (box[1] + box[3]) / 2 + rng.normal(0, centre) * h
    w, h = w * np.exp(rng.normal(0, scale)), h * np.exp(rng.normal(0, scale))
    return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])


def _loose(box: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A part of the object (one side of it) or a box too large around it."""
    x1, y1, x2, y2 = box
    w, h = x2 - x1, y2 - y1
    if rng.random() < 0.5:
        f = rng.uniform(0.35, 0.65)
        if rng.random() < 0.5:
            a = x1 if rng.random() < 0.5 else x2 - f * w
            part = np.array([a, y1, a + f * w, y2])
        else:
            a = y1 if rng.random() < 0.5 else y2 - f * h
            part = np.array([x1, a, x2, a + f * h])
        return _jitter(part, 0.03, 0.05, rng)
    gw, gh = np.array([w, h]) * rng.uniform(1.35, 1.8, 2)
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    return _jitter(np.array([cx - gw / 2, cy - gh / 2, cx + gw / 2, cy + gh / 2]), 0.1, 0.05, rng)


def _neighbours(gt: np.ndarray) -> list[tuple[int, int]]:
    """Pairs of objects closer than half the smaller one's size: a detector may box them as one."""
    pairs = []
    for i in range(len(gt)):
        for j in range(i + 1, len(gt)):
            gap_x = max(gt[i, 0], gt[j, 0]) - min(gt[i, 2], gt[j, 2])
            gap_y = max(gt[i, 1], gt[j, 1]) - min(gt[i, 3], gt[j, 3])
            size = min(gt[i, 2] - gt[i, 0], gt[i, 3] - gt[i, 1], gt[j, 2] - gt[j, 0],
                       gt[j, 3] - gt[j, 1])
            if max(gap_x, gap_y) < 0.5 * size:
                pairs.append((i, j))
    return pairs


def _background(gt: np.ndarray, width: int, height: int, count: int,
                rng: np.random.Generator) -> list[np.ndarray]:
    """Boxes of object-like size that overlap no object by IoU 0.3 or more."""
    if len(gt):
        sides = np.stack([gt[:, 2] - gt[:, 0], gt[:, 3] - gt[:, 1]], 1)
    else:
        sides = np.array([[width, height]]) * 0.15
    out: list[np.ndarray] = []
    for _ in range(count * 20):
        if len(out) == count:
            break
        w, h = sides[rng.integers(len(sides))] * np.exp(rng.normal(0, 0.3, 2))
        w, h = min(w, width * 0.9), min(h, height * 0.9)
        x, y = rng.uniform(0, width - w), rng.uniform(0, height - h)
        box = np.array([x, y, x + w, y + h])
        if not len(gt) or iou_matrix(box[None], gt).max() < 0.3:
            out.append(box)
    return out


MAX_REGIONS = 100   # default cap: UNITER's upper bound; fewer lose objects (docs/benchmarks.md)


def propose_regions(image: np.ndarray, max_regions: int = MAX_REGIONS, *, work_side: int = 640,
                    nms_iou: float = 0.5) -> Detections:
    """Class-agnostic object regions of an RGB uint8 image, best first, at most `max_regions`
    (default `MAX_REGIONS`, 100: UNITER takes 10-100 boxes, and on generated tabletop scenes of
    ~20 objects recall at IoU 0.5 passes 0.9 only at 60-100 regions, depending on the scenes).

    Candidates are the connected parts of what differs from the plain background (white paper)
    at several thresholds, and the regions of a selective-search-like grouping of superpixels,
    each on two difference maps: one that counts shadows as objects and one that does not.
    A learned sum of per-feature curves ranks them (`_objectness`); NMS removes near-copies.
    Tuned on generated tabletop scenes (objects on white paper in bins); the figures, and where
    it fails, are in docs/benchmarks.md.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be an [H, W, 3] uint8 RGB array; got {list(image.shape)} "
                         f"{image.dtype}")
    if max_regions < 1:
        raise ValueError(f"max_regions must be at least 1; got {max_regions}")
    height, width = image.shape[:2]
    boxes, features = candidate_features(image, work_side=work_side)
    if not len(boxes):
        whole = np.array([[0, 0, width, height]], np.float32)
        return Detections(whole, np.zeros(1, np.float32), ["proposal"])
    score = _objectness(features)
    keep = np.asarray(cv2.dnn.NMSBoxes(      # NMSBoxes keeps scores above its threshold only
        np.c_[boxes[:, :2], boxes[:, 2:] - boxes[:, :2]].tolist(),
        (score - score.min() + 1).tolist(), 0.0, nms_iou), dtype=np.int64).reshape(-1)
    keep = keep[:max_regions]
    return Detections(boxes[keep], score[keep].astype(np.float32), ["proposal"] * len(keep))


def candidate_features(image: np.ndarray, *, work_side: int = 640) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """Every candidate box (xyxy pixels of `image`) and its ranking features (`FEATURES`),
    before ranking and NMS: what `propose_regions` ranks, and what the ranking is fitted on
    (bench/bench_proposals.py --fit)."""
    height, width = image.shape[:2]
    scale = min(1.0, work_side / max(height, width))
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) \
        if scale < 1 else image
    small = cv2.GaussianBlur(_white_balance(small), (3, 3), 0)
    maps = _maps(small)
    boxes, votes = _candidates(small, maps)
    if not len(boxes):
        return np.zeros((0, 4), np.float32), np.zeros((0, len(FEATURES)), np.float32)
    features = _features(boxes, votes, maps)
    return clip_boxes(boxes / scale, width, height).astype(np.float32), features


def recall(proposals: np.ndarray, gt_boxes: np.ndarray, iou: float = 0.5) -> float:
    """Share of ground-truth boxes that some proposal overlaps with IoU >= `iou`."""
    gt = np.asarray(gt_boxes, np.float32).reshape(-1, 4)
    props = np.asarray(proposals, np.float32).reshape(-1, 4)
    if not len(gt):
        raise ValueError("recall needs at least one ground-truth box")
    if not len(props):
        return 0.0
    return float((iou_matrix(gt, props).max(axis=1) >= iou).mean())


# Sizes are shares of the working image (640 px on the long side) unless said otherwise.
MIN_AREA = 0.0002          # planted tiny/thin objects are 5 x 35 px, 0.0005 of 640 x 512
MIN_GROUP_AREA = 0.0005    # grouped regions: single superpixels are left out anyway
MAX_AREA = 0.15
MIN_SIDE = 3               # px
LEVELS = (15, 25, 40, 60)  # Lab distances from the background
GROUP_LEVEL, SUPERPIXEL_STEP, HIST_BINS = 25, 10, 8
FLOOR_LIGHTNESS = 75       # Lab lightness (0-255) below which a colourless area may be floor
SHADOW = 0.4               # a shadow darkens the paper by up to this share of its lightness
HOLE_AREA = 0.005          # enclosed areas up to this size count as object (white parts)
CANNY = (20, 50)           # on Lab lightness: outlines of white things on white paper
EDGE_NORM = 200.0          # Sobel magnitude (Lab) of a clear boundary between superpixels
DISK3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
DISK7 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))
SQUARE3 = np.ones((3, 3), np.uint8)
SQUARE5 = np.ones((5, 5), np.uint8)


@dataclass
class _Maps:
    """Per-pixel evidence at working scale that the candidate makers and the features share."""
    diff: np.ndarray              # Lab distance to the paper background (shadows included)
    robust: np.ndarray            # the same with shadows (darker, same colour) discounted
    plain: np.ndarray             # uint8: bright, grey, flat pixels (paper)
    surface: np.ndarray | None    # uint8: the sheets of paper, objects on them included
    grad: np.ndarray              # largest Sobel magnitude over the Lab channels
    edges: np.ndarray             # uint8 Canny edges of the lightness


def _white_balance(rgb: np.ndarray) -> np.ndarray:
    """Scale the channels so the brightest tenth of the picture (the paper) is grey: photos of
    white paper under warm light otherwise look coloured everywhere."""
    f = rgb.astype(np.float32)
    lum = f.sum(axis=2)
    ref = f[lum >= np.percentile(lum, 90)].mean(axis=0)
    return np.clip(f * (ref.max() / np.maximum(ref, 1.0)), 0, 255).astype(np.uint8)


def _maps(rgb: np.ndarray) -> _Maps:
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    chroma = np.hypot(lab[..., 1] - 128, lab[..., 2] - 128)
    texture = cv2.morphologyEx(lab[..., 0], cv2.MORPH_GRADIENT, SQUARE3)
    plain = ((chroma < 12) & (texture < 20) & (lab[..., 0] > 100)).astype(np.uint8)
    diff, robust = _background_difference(lab, plain)
    floor = _floor(lab, chroma)
    diff[floor] = robust[floor] = 0.0
    grad = np.zeros(plain.shape, np.float32)
    for c in range(3):
        grad = np.maximum(grad, cv2.magnitude(cv2.Sobel(lab[..., c], cv2.CV_32F, 1, 0),
                                              cv2.Sobel(lab[..., c], cv2.CV_32F, 0, 1)))
    edges = cv2.Canny(lab[..., 0].astype(np.uint8), *CANNY, L2gradient=True) // 255
    return _Maps(diff, robust, plain, _surfaces(plain), grad, edges)


def _background_difference(lab: np.ndarray, plain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colour distance of every pixel to the plain background around it, with and without
    shadows.

    The background is interpolated from the plain pixels by normalised convolution, so it
    follows uneven lighting. Objects cast shadows on the paper that join neighbours into one
    blob; the shadow-free map discounts darkening of up to `SHADOW` without a change of colour
    (which also loses grey objects: hence both maps). Far from any plain pixel (the floor
    around the bins) nothing is known: that counts as background when the picture has paper,
    as object otherwise.
    """
    sample = cv2.erode(plain, SQUARE5).astype(np.float32)
    # The background is smooth: blur at a quarter of the size, then scale back up.
    h, w = plain.shape
    quarter = (max(w // 4, 1), max(h // 4, 1))
    sigma = 0.05 * max(h, w) / 4

    def smooth(x: np.ndarray) -> np.ndarray:
        x = cv2.GaussianBlur(cv2.resize(x, quarter, interpolation=cv2.INTER_AREA), (0, 0), sigma)
        return cv2.resize(x, (w, h), interpolation=cv2.INTER_LINEAR)

    weight = smooth(sample)
    background = np.stack([smooth(lab[..., c] * sample) for c in range(3)],
                          axis=2) / np.maximum(weight, 1e-3)[..., None]
    delta = lab - background
    colour = delta[..., 1] ** 2 + delta[..., 2] ** 2
    diff = np.sqrt(colour + delta[..., 0] ** 2)
    darker = np.maximum(-delta[..., 0] - SHADOW * background[..., 0], 0)
    robust = np.sqrt(colour + np.maximum(delta[..., 0], 0) ** 2 + darker ** 2)
    unknown = weight < 0.02
    diff[unknown] = robust[unknown] = 0.0 if plain.mean() >= 0.05 else 255.0
    return diff, robust


def _floor(lab: np.ndarray, chroma: np.ndarray) -> np.ndarray:
    """The dark grey floor around the bins (a carpet): dark, colourless areas that reach the
    picture's border. Objects lie inside the bins, so it is background too."""
    dark = ((lab[..., 0] < FLOOR_LIGHTNESS) & (chroma < 12)).astype(np.uint8)
    labels = cv2.connectedComponents(cv2.morphologyEx(dark, cv2.MORPH_OPEN, SQUARE3),
                                     connectivity=4)[1]
    border = np.unique(np.r_[labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    return np.isin(labels, border[border > 0])


def _surfaces(plain: np.ndarray) -> np.ndarray | None:
    """Where objects can lie: sheets of paper, found as the plain areas (bright lines opened
    away) closed over what lies on them, each filled to the rotated rectangle around it.
    Cutting the foreground there detaches objects from the bin walls they touch."""
    h, w = plain.shape
    opened = cv2.morphologyEx(plain, cv2.MORPH_OPEN, SQUARE5)
    closed = cv2.morphologyEx(opened, cv2.MORPH_CLOSE,
                              cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15)))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=4)
    surface = np.zeros_like(plain)
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] < 0.02 * h * w:
            continue
        ys, xs = np.nonzero((labels == i) & (opened > 0))
        if len(xs) >= 3:
            rect = cv2.minAreaRect(np.stack([xs, ys], 1).astype(np.int32))
            cv2.fillPoly(surface, [np.round(cv2.boxPoints(rect)).astype(np.int32)], 1)
    return surface if surface.any() else None


def _foreground(score: np.ndarray, level: float, edges: np.ndarray) -> np.ndarray:
    """Pixels further than `level` from the background, specks opened away, plus the small
    areas that they and the edges enclose: the white parts of objects on white paper (a
    brush's bristles, a white box) show only as an outline."""
    fg = cv2.morphologyEx((score > level).astype(np.uint8), cv2.MORPH_OPEN, DISK3)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(1 - (fg | edges), connectivity=4)
    enclosed = stats[:, cv2.CC_STAT_AREA] <= HOLE_AREA * fg.size
    enclosed[0] = False
    return fg | enclosed[labels].astype(np.uint8)


def _candidates(rgb: np.ndarray, maps: _Maps) -> tuple[np.ndarray, np.ndarray]:
    """Unique candidate boxes (working scale) and how often each maker found each one:
    [K, 2] counts from the connected parts and from the grouping."""
    made = []
    for score in (maps.diff, maps.robust):
        made.append((_component_boxes(score, maps.surface, maps.edges), 0))
        made.append((_grouped_boxes(rgb, score, maps.grad, maps.edges), 1))
    boxes = np.concatenate([b for b, _ in made])
    if not len(boxes):
        return np.zeros((0, 4), np.float32), np.zeros((0, 2), np.float32)
    source = np.concatenate([np.full(len(b), s) for b, s in made])
    boxes, inverse = np.unique(boxes, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    votes = np.stack([np.bincount(inverse[source == s], minlength=len(boxes)) for s in (0, 1)],
                     axis=1)
    return boxes.astype(np.float32), votes.astype(np.float32)


def _keep(boxes: np.ndarray, shape: tuple[int, int], min_area: float) -> np.ndarray:
    """Boxes [x1, y1, x2, y2] of a plausible size that do not touch the picture's border."""
    h, w = shape
    bw, bh = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    ok = ((bw * bh >= min_area * h * w) & (bw * bh <= MAX_AREA * h * w)
          & (np.minimum(bw, bh) >= MIN_SIDE) & (boxes[:, 0] > 0) & (boxes[:, 1] > 0)
          & (boxes[:, 2] < w) & (boxes[:, 3] < h))
    return boxes[ok]


def _component_boxes(score: np.ndarray, surface: np.ndarray | None,
                     edges: np.ndarray) -> np.ndarray:
    """Boxes of the foreground's connected parts, over thresholds, erosions and surfaces."""
    boxes = [np.zeros((0, 4))]
    for level in LEVELS:
        fg = _foreground(score, level, edges)
        for mask in (fg,) if surface is None else (fg, fg & surface):
            for erode in (0, 3):     # erosion splits objects that touch; boxes grow back after
                part = cv2.erode(mask, SQUARE3, iterations=erode) if erode else mask
                stats = cv2.connectedComponentsWithStats(part, connectivity=4)[2][1:, :4]
                xy = stats[:, :2] - erode
                boxes.append(np.c_[xy, xy + stats[:, 2:4] + 2 * erode])
    return _keep(np.concatenate(boxes), score.shape, MIN_AREA)


def _grouped_boxes(rgb: np.ndarray, score: np.ndarray, grad: np.ndarray,
                   edges: np.ndarray) -> np.ndarray:
    """Selective-search-style grouping (Uijlings et al. 2013) of the foreground: watershed
    superpixels merged by colour-histogram, box-fill and boundary-strength similarity; every
    merged region gives a box. Touching objects of different colours, or with a clear edge
    between them, stay apart long enough for each to get its own box. Each round merges all
    pairs that are each other's most similar neighbour, which keeps the loop in numpy."""
    fg = _foreground(score, GROUP_LEVEL, edges)
    labels, n = _superpixels(rgb, fg)
    if n < 2:
        return np.zeros((0, 4))
    size, hist, box = _region_stats(rgb, labels, n)
    pairs, strength, length = _adjacency(labels, grad, n)
    fg_area = float(max(fg.sum(), 1))
    made = [np.zeros((0, 4))]
    key = 2 * n                          # region ids stay below 2n: they pack into one int64
    while len(pairs):
        u, v = pairs[:, 0], pairs[:, 1]
        lo, hi = np.minimum(box[u, :2], box[v, :2]), np.maximum(box[u, 2:], box[v, 2:])
        # selective search's size + fill terms add up to 2 - (union box area) / (area)
        similarity = (np.minimum(hist[u], hist[v]).sum(axis=1) + 2
                      - (hi[:, 0] - lo[:, 0]) * (hi[:, 1] - lo[:, 1]) / fg_area
                      + np.clip(1 - strength / length / EDGE_NORM, 0, 1))
        best = _best_pair_of_each(u, v, similarity, len(box))
        e = np.flatnonzero((best[u] == np.arange(len(u))) & (best[v] == np.arange(len(u))))
        a, b = u[e], v[e]
        new = len(box) + np.arange(len(e))
        sa, sb = size[a, None], size[b, None]
        size = np.r_[size, sa[:, 0] + sb[:, 0]]
        hist = np.r_[hist, (hist[a] * sa + hist[b] * sb) / (sa + sb)]
        box = np.r_[box, np.c_[lo[e], hi[e]]]
        made.append(box[new])
        remap = np.arange(len(box))
        remap[a] = remap[b] = new
        u, v = remap[u], remap[v]
        outer = u != v
        keys, inverse = np.unique(np.minimum(u, v)[outer] * key + np.maximum(u, v)[outer],
                                  return_inverse=True)
        pairs = np.stack([keys // key, keys % key], axis=1)
        strength = np.bincount(inverse, strength[outer])
        length = np.bincount(inverse, length[outer])
    return _keep(np.concatenate(made), score.shape, MIN_GROUP_AREA)


def _superpixels(rgb: np.ndarray, fg: np.ndarray) -> tuple[np.ndarray, int]:
    """Watershed (on colour) from a grid of seeds inside the foreground: labels 0..n-1 there,
    -1 on the background and on the 1 px lines between superpixels."""
    h, w = fg.shape
    ys, xs = np.mgrid[SUPERPIXEL_STEP // 2:h:SUPERPIXEL_STEP,
                      SUPERPIXEL_STEP // 2:w:SUPERPIXEL_STEP]
    seeds = fg[ys, xs] > 0
    ys, xs = ys[seeds], xs[seeds]
    n = len(ys)
    markers = np.zeros((h, w), np.int32)
    markers[cv2.dilate(fg, SQUARE3) == 0] = 1
    markers[ys, xs] = np.arange(2, n + 2)
    cv2.watershed(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), markers)
    return np.where((fg > 0) & (markers >= 2), markers - 2, -1), n


def _region_stats(rgb: np.ndarray, labels: np.ndarray,
                  n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel count, normalised Lab histogram and box of each superpixel."""
    flat = labels.ravel()
    inside = np.flatnonzero(flat >= 0)
    ids = flat[inside]
    quant = (cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).reshape(-1, 3)[inside].astype(np.int64)
             * HIST_BINS) // 256
    size = np.bincount(ids, minlength=n).astype(np.float64)
    hist = np.concatenate([np.bincount(ids * HIST_BINS + quant[:, c], minlength=n * HIST_BINS)
                           .reshape(n, HIST_BINS) for c in range(3)], axis=1)
    hist = hist / (np.maximum(size, 1)[:, None] * 3)
    order = np.argsort(ids, kind="stable")
    yy, xx = np.divmod(inside[order], labels.shape[1])
    present, starts = np.unique(ids[order], return_index=True)
    box = np.zeros((n, 4))
    box[present] = np.stack([np.minimum.reduceat(xx, starts), np.minimum.reduceat(yy, starts),
                             np.maximum.reduceat(xx, starts) + 1,
                             np.maximum.reduceat(yy, starts) + 1], axis=1)
    return size, hist, box


def _adjacency(labels: np.ndarray, grad: np.ndarray,
               n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of touching superpixels [P, 2], the summed gradient along their common boundary
    and its length in pixel pairs. Watershed draws 1 px lines between regions, so look 1 and
    2 px away (and take the line's own gradient too)."""
    h, w = labels.shape
    keys, strength = [], []
    for dy, dx in ((0, 1), (1, 0), (0, 2), (2, 0)):
        a, b = labels[:h - dy, :w - dx], labels[dy:, dx:]
        g = np.maximum(grad[:h - dy, :w - dx], grad[dy:, dx:])
        if dy + dx == 2:
            g = np.maximum(g, grad[dy // 2:h - dy + dy // 2, dx // 2:w - dx + dx // 2])
        m = (a >= 0) & (b >= 0) & (a != b)
        keys.append(np.minimum(a[m], b[m]).astype(np.int64) * n + np.maximum(a[m], b[m]))
        strength.append(g[m])
    keys, inverse = np.unique(np.concatenate(keys), return_inverse=True)
    return (np.stack([keys // n, keys % n], axis=1),
            np.bincount(inverse, np.concatenate(strength)), np.bincount(inverse).astype(float))


def _best_pair_of_each(u: np.ndarray, v: np.ndarray, similarity: np.ndarray,
                       regions: int) -> np.ndarray:
    """For every region, the index of its most similar pair (-1 if it has none)."""
    ends = np.r_[u, v]
    index = np.r_[np.arange(len(u)), np.arange(len(u))]
    order = np.lexsort((np.r_[similarity, similarity], ends))
    last = np.r_[ends[order][1:] != ends[order][:-1], True]     # the highest of each region
    best = np.full(regions, -1)
    best[ends[order][last]] = index[order][last]
    return best


FEATURES = ("agree", "votes_parts", "votes_grouping", "contrast", "fg_inside", "fg_border",
            "robust_inside", "robust_border", "long_thin", "on_surface", "log_area",
            "log_aspect", "edge_rim", "edge_inside", "plain_ring", "robust_contrast")


def _features(boxes: np.ndarray, votes: np.ndarray, maps: _Maps) -> np.ndarray:
    """What the ranking sees of each candidate box, [K, len(FEATURES)] float32.

    agree: log of how many candidates (with repeats) have nearly the same box: a box that many
    thresholds and groupings find is likely a whole object. votes_parts / votes_grouping: how
    often the connected parts and the grouping made exactly this box. contrast: mean (capped)
    difference inside the box minus that in a ring around it. fg_inside / fg_border: foreground
    (stripes closed) inside the box and in a thin band just outside it: a box around part of an
    object cuts through foreground. robust_inside / robust_border / robust_contrast: the same on
    the shadow-free map. long_thin: long thin boxes are bin walls and paper edges. on_surface:
    share of the box on the sheets of paper (1 where the picture has none). log_area /
    log_aspect: size (share of the image) and elongation. edge_rim / edge_inside: mean gradient
    on a 4 px band along the box's outline, and inside the box. plain_ring: paper around it.
    """
    h, w = maps.diff.shape
    bw, bh = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    grow = np.c_[-bw, -bh, bw, bh] * 0.1 + [-2, -2, 2, 2]
    pad = np.maximum(2, 0.08 * np.minimum(bw, bh))
    band = np.c_[-pad, -pad, pad, pad]
    rim_out, rim_in = np.array([-2, -2, 2, 2]), np.array([2, 2, -2, -2])

    def means(image: np.ndarray, *regions: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(sum, area) of `image` over each box moved out by each offset ([4] or [K, 4])."""
        integral = cv2.integral(image.astype(np.float32))
        out = []
        for offset in regions:
            x1, y1, x2, y2 = (np.clip(np.round(boxes[:, i] + offset[..., i]), 0, side)
                              .astype(int) for i, side in enumerate((w, h, w, h)))
            total = integral[y2, x2] - integral[y1, x2] - integral[y2, x1] + integral[y1, x1]
            out.append((total, np.maximum((x2 - x1) * (y2 - y1), 1)))
        return out

    def ring(inner: tuple, outer: tuple) -> np.ndarray:
        return (outer[0] - inner[0]) / np.maximum(outer[1] - inner[1], 1)

    zero = np.zeros(4)
    c_in, c_ring = means(np.minimum(maps.diff, 80) / 80, zero, grow)
    r_in, r_ring = means(np.minimum(maps.robust, 80) / 80, zero, grow)
    fg = cv2.morphologyEx((maps.diff > GROUP_LEVEL).astype(np.uint8), cv2.MORPH_CLOSE, DISK7)
    rob = cv2.morphologyEx((maps.robust > GROUP_LEVEL).astype(np.uint8), cv2.MORPH_CLOSE, DISK7)
    f_in, f_band = means(fg, zero, band)
    o_in, o_band = means(rob, zero, band)
    p_in, p_ring = means(maps.plain, zero, grow)
    edge = np.minimum(maps.grad, EDGE_NORM) / EDGE_NORM
    g_out, g_core = means(edge, rim_out, rim_in)
    g_in, = means(edge, zero)
    if maps.surface is not None:
        s_in, = means(cv2.dilate(maps.surface, np.ones((9, 9), np.uint8)), zero)
        on_surface = s_in[0] / s_in[1]
    else:
        on_surface = np.ones(len(boxes))
    long_thin = np.where(np.maximum(bw, bh) > 0.25 * max(h, w),
                         np.clip((np.maximum(bw / bh, bh / bw) - 3) / 3, 0, 1), 0)
    return np.stack([
        np.log(_agreement(boxes, votes.sum(axis=1))), np.log1p(votes[:, 0]),
        np.log1p(votes[:, 1]), c_in[0] / c_in[1] - ring(c_in, c_ring),
        f_in[0] / f_in[1], ring(f_in, f_band), o_in[0] / o_in[1], ring(o_in, o_band),
        long_thin, on_surface, np.log(bw * bh / (h * w)), np.abs(np.log(bw / bh)),
        ring(g_core, g_out), g_in[0] / g_in[1], ring(p_in, p_ring),
        r_in[0] / r_in[1] - ring(r_in, r_ring)], axis=1).astype(np.float32)


def _agreement(boxes: np.ndarray, votes: np.ndarray, iou: float = 0.75) -> np.ndarray:
    """Votes of all candidates with IoU > `iou` with each box (itself included); float32 and
    without the IoU itself: inter / union > t  <=>  inter (1 + t) > t (area_a + area_b)."""
    b = boxes.astype(np.float32)
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    iw = np.minimum(b[:, None, 2], b[None, :, 2]) - np.maximum(b[:, None, 0], b[None, :, 0])
    ih = np.minimum(b[:, None, 3], b[None, :, 3]) - np.maximum(b[:, None, 1], b[None, :, 1])
    inter = np.maximum(iw, 0) * np.maximum(ih, 0)
    same = inter * (1 + iou) > iou * (area[:, None] + area[None, :])
    return same.astype(np.float32) @ votes.astype(np.float32)


def _objectness(features: np.ndarray) -> np.ndarray:
    """Score of each candidate: a sum of one piecewise-linear curve per feature (a logistic
    additive model), fitted on generated tabletop scenes by bench/bench_proposals.py --fit."""
    score = np.full(len(features), RANKING_BIAS, np.float64)
    for i, name in enumerate(FEATURES):
        knots, values = RANKING[name]
        score += np.interp(features[:, i], knots, values)
    return score


# Fitted by `python bench/bench_proposals.py --fit 5,7,13` (see there): generator seeds 5, 7
# and 13, 20 tabletop scenes each (91,637 candidates, 14,015 of them positive), apart from
# the seeds reported in docs/benchmarks.md (11) and tested in tests/test_proposals.py (3).
# Knots are quantiles of each feature over those candidates, values the curve's height there.
RANKING_BIAS = -8.1627
RANKING: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "agree": ((0, 0.6931, 1.386, 2.079, 4.615), (-0.9922, -0.9518, -0.8467, -0.1462, 2.937)),
    "votes_parts": ((0, 0.6931, 2.833), (1.222, 1.457, -2.679)),
    "votes_grouping": ((0, 0.6931, 1.099, 4.007), (0.1566, -0.1622, -0.1298, 0.1354)),
    "contrast": ((-0.8719, 0.007938, 0.1334, 0.2618, 0.8808), (-0.23, -0.09759, -0.1234, 0.09563, 0.3554)),
    "fg_inside": ((0, 0.7493, 0.9603, 1), (-1.416, -0.2252, 0.5957, 1.045)),
    "fg_border": ((0, 0.6462, 0.8148, 0.9947, 1), (1.608, 0.4618, -0.4165, -0.4318, -1.221)),
    "robust_inside": ((0, 0.4545, 0.7525, 0.943, 1), (0.4042, -0.2934, -0.5708, 0.1384, 0.3216)),
    "robust_border": ((0, 0.2077, 0.4113, 0.6289, 1), (0.8159, 0.3125, 0.2656, 0.1385, -1.533)),
    "long_thin": ((0, 1), (2.568, -2.568)),
    "on_surface": ((0, 0.5931, 1), (0.2308, -0.3239, 0.09309)),
    "log_area": ((-8.51, -6.734, -5.945, -4.942, -1.899), (-2.349, -1.48, -0.3279, 2.023, 2.134)),
    "log_aspect": ((0, 0.2113, 0.5978, 1.137, 4.357), (0.7267, 0.8604, 0.5902, 0.5365, -2.714)),
    "edge_rim": ((0.01487, 0.3657, 0.4643, 0.5886, 1.015), (0.9436, 1.574, 0.9736, 0.5116, -4.003)),
    "edge_inside": ((0.01257, 0.2413, 0.3132, 0.4323, 1), (-2.485, -0.6343, -0.4442, 0.169, 3.395)),
    "plain_ring": ((0, 0.1326, 0.2714, 0.42, 1), (-0.6257, 0.6657, 0.351, 0.3731, -0.7641)),
    "robust_contrast": ((-0.8844, 0.02964, 0.1828, 0.3139, 0.8486), (1.709, -0.4341, -0.7395, -0.4249, -0.111)),
}
