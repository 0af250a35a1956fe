"""Region lists for images without precomputed detector output.

`simulate_detections` turns ground-truth boxes into what a Faster R-CNN would give (jittered,
merged, missed, duplicated boxes and background false positives), so the paper's IoU rules for
building samples have realistic material. `propose_regions` finds object-like regions in any
image with OpenCV alone; the headless wheel has no ximgproc, so the selective-search grouping
it relies on is written out here.
"""

from __future__ import annotations

import heapq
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


def propose_regions(image: np.ndarray, max_regions: int = 40, *, work_side: int = 640,
                    nms_iou: float = 0.5) -> Detections:
    """Class-agnostic object regions of an RGB uint8 image, best first, at most `max_regions`.

    Candidates: the connected parts of the image that differ from the plain background around
    them (white paper, a table top), at several thresholds, with and without erosion (which
    splits objects that touch), and the regions of a selective-search-like grouping of
    superpixels (which separates touching objects of different colours). Candidates are ranked
    by how many candidates agree on the box, how much the box stands out from a ring around it,
    how much of it is foreground and how little foreground its border cuts; NMS removes
    near-copies. Tuned on tabletop pictures (objects on white paper in bins): the figures, and
    where it fails, are in docs/benchmarks.md.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be an [H, W, 3] uint8 RGB array; got {list(image.shape)} "
                         f"{image.dtype}")
    if max_regions < 1:
        raise ValueError(f"max_regions must be at least 1; got {max_regions}")
    height, width = image.shape[:2]
    scale = min(1.0, work_side / max(height, width))
    small = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) \
        if scale < 1 else image
    small = cv2.GaussianBlur(_white_balance(small), (3, 3), 0)
    diff, plain = _background_difference(small)
    boxes = np.concatenate([_component_boxes(diff, _surfaces(plain)),
                            _grouped_boxes(small, diff)])
    if not len(boxes):
        whole = np.array([[0, 0, width, height]], np.float32)
        return Detections(whole, np.zeros(1, np.float32), ["proposal"])
    boxes, votes = np.unique(boxes, axis=0, return_counts=True)
    boxes = boxes.astype(np.float32)
    score = _objectness(boxes, votes, diff)
    keep = np.asarray(cv2.dnn.NMSBoxes(      # NMSBoxes drops scores below its threshold: shift
        np.c_[boxes[:, :2], boxes[:, 2:] - boxes[:, :2]].tolist(),
        (score - score.min()).tolist(), 0.0, nms_iou), dtype=np.int64).reshape(-1)
    keep = keep[:max_regions]
    out = clip_boxes(boxes[keep] / scale, width, height).astype(np.float32)
    return Detections(out, score[keep].astype(np.float32), ["proposal"] * len(keep))


def recall(proposals: np.ndarray, gt_boxes: np.ndarray, iou: float = 0.5) -> float:
    """Share of ground-truth boxes that some proposal overlaps with IoU >= `iou`."""
    gt = np.asarray(gt_boxes, np.float32).reshape(-1, 4)
    props = np.asarray(proposals, np.float32).reshape(-1, 4)
    if not len(gt):
        raise ValueError("recall needs at least one ground-truth box")
    if not len(props):
        return 0.0
    return float((iou_matrix(gt, props).max(axis=1) >= iou).mean())


MIN_AREA, MIN_GROUP_AREA, MAX_AREA = 0.001, 0.003, 0.15   # of the image
MIN_SIDE = 3                                              # px at working scale
LEVELS = (15, 25, 40, 60)                                 # Lab distances from the background
GROUP_LEVEL, SUPERPIXEL_STEP, HIST_BINS = 25, 10, 8
DISK3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
SQUARE3 = np.ones((3, 3), np.uint8)


def _white_balance(rgb: np.ndarray) -> np.ndarray:
    """Scale the channels so the brightest tenth of the picture (the paper) is grey: photos of
    white paper under warm light otherwise look coloured everywhere."""
    f = rgb.astype(np.float32)
    lum = f.sum(axis=2)
    ref = f[lum >= np.percentile(lum, 90)].mean(axis=0)
    return np.clip(f * (ref.max() / np.maximum(ref, 1.0)), 0, 255).astype(np.uint8)


def _background_difference(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colour distance (Lab) of every pixel to the plain background around it, and the mask of
    plain (bright, grey, flat) pixels.

    The background is interpolated from the plain pixels by normalised convolution, so it
    follows uneven lighting; far from any plain pixel (a dark floor) everything counts as
    different.
    """
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    chroma = np.hypot(lab[..., 1] - 128, lab[..., 2] - 128)
    texture = cv2.morphologyEx(lab[..., 0], cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    plain = ((chroma < 12) & (texture < 20) & (lab[..., 0] > 100)).astype(np.uint8)
    sample = cv2.erode(plain, np.ones((5, 5), np.uint8)).astype(np.float32)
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
    diff = np.sqrt(((lab - background) ** 2).sum(axis=2))
    diff[weight < 0.02] = 255.0
    return diff, plain


def _surfaces(plain: np.ndarray) -> np.ndarray | None:
    """Where objects can lie: the convex hull of each large plain area (a sheet of paper).
    Cutting the foreground there detaches objects from the bin walls they touch."""
    h, w = plain.shape
    n, labels, stats, _ = cv2.connectedComponentsWithStats(plain, connectivity=4)
    surface = np.zeros_like(plain)
    for i in np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= 0.02 * h * w):
        if i == 0:
            continue
        contours = cv2.findContours((labels == i).astype(np.uint8), cv2.RETR_EXTERNAL,
                                    cv2.CHAIN_APPROX_SIMPLE)[0]
        cv2.fillPoly(surface, [cv2.convexHull(np.concatenate(contours))], 1)
    return surface if surface.any() else None


def _keep(boxes: np.ndarray, shape: tuple[int, int], min_area: float) -> np.ndarray:
    """Boxes [x1, y1, x2, y2] of a plausible size that do not touch the picture's border."""
    h, w = shape
    bw, bh = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    ok = ((bw * bh >= min_area * h * w) & (bw * bh <= MAX_AREA * h * w)
          & (np.minimum(bw, bh) >= MIN_SIDE) & (boxes[:, 0] > 0) & (boxes[:, 1] > 0)
          & (boxes[:, 2] < w) & (boxes[:, 3] < h))
    return boxes[ok]


def _component_boxes(diff: np.ndarray, surface: np.ndarray | None) -> np.ndarray:
    """Boxes of the foreground's connected parts, over thresholds, erosions and surfaces."""
    boxes = []
    for threshold in LEVELS:
        fg = cv2.morphologyEx((diff > threshold).astype(np.uint8), cv2.MORPH_OPEN, DISK3)
        for mask in (fg, None if surface is None else fg & surface):
            if mask is None:
                continue
            for erode in (0, 3):     # erosion splits objects that touch; boxes grow back after
                part = cv2.erode(mask, SQUARE3, iterations=erode) if erode else mask
                stats = cv2.connectedComponentsWithStats(part, connectivity=4)[2][1:, :4]
                xy = stats[:, :2] - erode
                boxes.append(np.c_[xy, xy + stats[:, 2:4] + 2 * erode])
    return _keep(np.concatenate(boxes), diff.shape, MIN_AREA) if boxes else np.zeros((0, 4))


def _grouped_boxes(rgb: np.ndarray, diff: np.ndarray) -> np.ndarray:
    """Selective-search-style grouping (Uijlings et al. 2013) of the foreground: watershed
    superpixels, merged greedily by colour-histogram and box-fill similarity; every region of
    the hierarchy gives a box. Touching objects of different colours stay apart long enough
    for each to get its own box."""
    fg = cv2.morphologyEx((diff > GROUP_LEVEL).astype(np.uint8), cv2.MORPH_OPEN, DISK3)
    h, w = fg.shape
    ys, xs = np.mgrid[SUPERPIXEL_STEP // 2:h:SUPERPIXEL_STEP,
                      SUPERPIXEL_STEP // 2:w:SUPERPIXEL_STEP]
    seeds = fg[ys, xs] > 0
    ys, xs = ys[seeds], xs[seeds]
    n = len(ys)
    if n < 2:
        return np.zeros((0, 4))
    markers = np.zeros((h, w), np.int32)
    markers[cv2.dilate(fg, SQUARE3) == 0] = 1
    markers[ys, xs] = np.arange(2, n + 2)
    cv2.watershed(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), markers)
    labels = np.where((fg > 0) & (markers >= 2), markers - 2, -1)

    flat = labels.ravel()
    inside = flat >= 0
    ids = flat[inside]
    quant = (cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).reshape(-1, 3)[inside].astype(np.int64)
             * HIST_BINS) // 256
    size = np.zeros(2 * n)
    size[:n] = np.bincount(ids, minlength=n)
    hist = np.zeros((2 * n, 3 * HIST_BINS))
    for c in range(3):
        hist[:n, c * HIST_BINS:(c + 1) * HIST_BINS] = np.bincount(
            ids * HIST_BINS + quant[:, c], minlength=n * HIST_BINS).reshape(n, HIST_BINS)
    hist[:n] /= np.maximum(size[:n], 1)[:, None] * 3
    order = np.argsort(ids, kind="stable")
    yy, xx = np.divmod(np.flatnonzero(inside)[order], w)
    present, starts = np.unique(ids[order], return_index=True)
    box = np.zeros((2 * n, 4))
    box[present] = np.stack([np.minimum.reduceat(xx, starts), np.minimum.reduceat(yy, starts),
                             np.maximum.reduceat(xx, starts) + 1,
                             np.maximum.reduceat(yy, starts) + 1], axis=1)

    # Neighbours: watershed draws 1 px lines between regions, so look 1 and 2 px away.
    neighbours: list[set[int]] = [set() for _ in range(2 * n)]
    for dy, dx in ((0, 1), (1, 0), (0, 2), (2, 0)):
        a, b = labels[:h - dy, :w - dx].ravel(), labels[dy:, dx:].ravel()
        m = (a >= 0) & (b >= 0) & (a != b)
        for u, v in np.unique(np.stack([a[m], b[m]], axis=1), axis=0).tolist():
            neighbours[u].add(v)
            neighbours[v].add(u)
    fg_area = float(max(fg.sum(), 1))

    def similarity(k: int, others: list[int]) -> np.ndarray:
        o = np.array(others)
        union = np.concatenate([np.minimum(box[o, :2], box[k, :2]),
                                np.maximum(box[o, 2:], box[k, 2:])], axis=1)
        union_area = (union[:, 2] - union[:, 0]) * (union[:, 3] - union[:, 1])
        # selective search's size + fill terms add up to 2 - (union box area) / (area)
        return np.minimum(hist[o], hist[k]).sum(axis=1) + 2 - union_area / fg_area

    heap = [(-s, u, v) for u in range(n) if size[u] and neighbours[u]
            for v, s in zip(sorted(neighbours[u]),
                            similarity(u, sorted(neighbours[u])).tolist(), strict=True) if u < v]
    heapq.heapify(heap)
    alive = size > 0
    k = n
    while heap:
        _, u, v = heapq.heappop(heap)
        if not (alive[u] and alive[v]):
            continue
        size[k] = size[u] + size[v]
        hist[k] = (hist[u] * size[u] + hist[v] * size[v]) / size[k]
        box[k, :2] = np.minimum(box[u, :2], box[v, :2])
        box[k, 2:] = np.maximum(box[u, 2:], box[v, 2:])
        alive[u] = alive[v] = False
        alive[k] = True
        neighbours[k] = (neighbours[u] | neighbours[v]) - {u, v}
        for t in neighbours[k]:
            neighbours[t] -= {u, v}
            neighbours[t].add(k)
        if neighbours[k]:
            others = sorted(neighbours[k])
            for t, s in zip(others, similarity(k, others).tolist(), strict=True):
                heapq.heappush(heap, (-s, k, t))
        k += 1
    made = box[:k][size[:k] > 0]
    return _keep(made, diff.shape, MIN_GROUP_AREA)


def _objectness(boxes: np.ndarray, votes: np.ndarray, diff: np.ndarray) -> np.ndarray:
    """Score of each candidate box; weights set by hand on generated tabletop scenes."""
    h, w = diff.shape
    bw, bh = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]

    def mean_in(integral: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x1, y1, x2, y2 = (np.clip(np.round(b[:, i]), 0, side).astype(int)
                          for i, side in enumerate((w, h, w, h)))
        total = integral[y2, x2] - integral[y1, x2] - integral[y2, x1] + integral[y1, x1]
        return total, np.maximum((x2 - x1) * (y2 - y1), 1)

    agree = (iou_matrix(boxes, boxes) > 0.75).astype(np.float32) @ votes  # same box, found often
    # contrast: mean (capped) difference inside the box minus that in a ring around it
    capped = cv2.integral(np.minimum(diff, 80).astype(np.float32) / 80)
    ring = boxes + np.c_[-0.1 * bw - 2, -0.1 * bh - 2, 0.1 * bw + 2, 0.1 * bh + 2]
    s_in, a_in = mean_in(capped, boxes)
    s_out, a_out = mean_in(capped, ring)
    contrast = s_in / a_in - (s_out - s_in) / np.maximum(a_out - a_in, 1)
    # foreground (stripes closed) inside the box, and in a thin band just outside it: a box
    # around part of an object cuts through foreground
    fg = cv2.morphologyEx((diff > GROUP_LEVEL).astype(np.uint8), cv2.MORPH_CLOSE,
                          cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)))
    filled = cv2.integral(fg.astype(np.float32))
    f_in, _ = mean_in(filled, boxes)
    pad = np.maximum(2, 0.08 * np.minimum(bw, bh))
    f_band, a_band = mean_in(filled, boxes + np.c_[-pad, -pad, pad, pad])
    fg_inside = f_in / a_in
    fg_border = (f_band - f_in) / np.maximum(a_band - a_in, 1)
    # long thin boxes (a quarter of the picture and more) are bin walls and paper edges
    long_thin = np.where(np.maximum(bw, bh) > 0.25 * max(h, w),
                         np.clip((np.maximum(bw / bh, bh / bw) - 3) / 3, 0, 1), 0)
    return (4 * np.log(agree) / np.log(50) + 2 * contrast + 1.5 * fg_inside - 4.5 * fg_border
            - 2 * long_thin)
