"""Region lists for images without precomputed detector output.

`simulate_detections` turns ground-truth boxes into what a Faster R-CNN would give (jittered,
merged, missed, duplicated boxes and background false positives), so the paper's IoU rules for
building samples have realistic material. `propose_regions` finds object-like regions in any
image with OpenCV alone (the headless wheel has no ximgproc, so no selective search).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .boxes import clip_boxes, iou_matrix

MIN_SIDE = 2.0   # px; thinner simulated boxes are dropped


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
        if box[2] - box[0] >= MIN_SIDE and box[3] - box[1] >= MIN_SIDE:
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


def propose_regions(image: np.ndarray, max_regions: int = 40, *, work_side: int = 480,
                    nms_iou: float = 0.5) -> Detections:
    """Class-agnostic object regions of an RGB uint8 image, best first, at most `max_regions`.

    Candidates are the connected parts of the image that differ from the locally estimated
    plain background (white paper, table top), at several thresholds and erosions, plus closed
    edge contours. Each is scored by how well its mask fills the box, how closely the mask's
    outline follows image edges, how many other candidates agree on it, and how much it stands
    out from its surroundings; NMS then removes near-copies. Tuned on tabletop pictures (objects
    on white paper in bins); on busier photos expect fewer objects found.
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
    diff = _background_difference(small)
    edges = cv2.Canny(cv2.cvtColor(small, cv2.COLOR_RGB2GRAY), 40, 120)
    cand = _candidates(diff, edges)
    if not len(cand):
        whole = np.array([[0, 0, width, height]], np.float32)
        return Detections(whole, np.zeros(1, np.float32), ["proposal"])
    boxes, score = cand[:, :4], _objectness(cand, diff)
    keep = np.asarray(cv2.dnn.NMSBoxes(
        np.c_[boxes[:, :2], boxes[:, 2:] - boxes[:, :2]].tolist(), score.tolist(), 0.0,
        nms_iou), dtype=np.int64).reshape(-1)[:max_regions]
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


def _white_balance(rgb: np.ndarray) -> np.ndarray:
    """Scale the channels so the brightest tenth of the picture (the paper) is grey: photos of
    white paper under warm light otherwise look coloured everywhere."""
    f = rgb.astype(np.float32)
    lum = f.sum(axis=2)
    ref = f[lum >= np.percentile(lum, 90)].mean(axis=0)
    return np.clip(f * (ref.max() / np.maximum(ref, 1.0)), 0, 255).astype(np.uint8)


def _background_difference(rgb: np.ndarray) -> np.ndarray:
    """Colour distance (Lab) of every pixel to the plain background around it.

    The background is interpolated from bright, grey, flat pixels by normalised convolution, so
    it follows uneven lighting; far from any such pixel (a dark floor) everything counts as
    different.
    """
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    chroma = np.hypot(lab[..., 1] - 128, lab[..., 2] - 128)
    texture = cv2.morphologyEx(lab[..., 0], cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    plain = ((chroma < 12) & (texture < 20) & (lab[..., 0] > 100)).astype(np.float32)
    plain = cv2.erode(plain, np.ones((5, 5), np.uint8))
    sigma = 0.05 * max(rgb.shape[:2])
    weight = cv2.GaussianBlur(plain, (0, 0), sigma)
    background = np.stack([cv2.GaussianBlur(lab[..., c] * plain, (0, 0), sigma)
                           for c in range(3)], axis=2) / np.maximum(weight, 1e-3)[..., None]
    diff = np.sqrt(((lab - background) ** 2).sum(axis=2))
    diff[weight < 0.02] = 255.0
    return diff


def _candidates(diff: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Rows [x1, y1, x2, y2, fill, edge_fit] at working scale."""
    h, w = diff.shape
    area = (0.003 * h * w, 0.15 * h * w)

    def fits(x: int, y: int, bw: int, bh: int) -> bool:
        return (area[0] <= bw * bh <= area[1] and min(bw, bh) >= 5 and x > 0 and y > 0
                and x + bw < w and y + bh < h)

    near_edge = cv2.distanceTransform((edges == 0).astype(np.uint8), cv2.DIST_L2, 3) <= 2
    rows: list[tuple] = []
    k3 = np.ones((3, 3), np.uint8)
    for threshold in (15, 25, 40, 60):
        mask = cv2.morphologyEx((diff > threshold).astype(np.uint8), cv2.MORPH_OPEN, k3)
        for erode in (0, 2, 4):     # erosion splits objects that touch; boxes grow back after
            part = cv2.erode(mask, k3, iterations=erode) if erode else mask
            n, labels, stats, _ = cv2.connectedComponentsWithStats(part, connectivity=4)
            for i in range(1, n):
                x, y, bw, bh = stats[i, :4] + np.array([-erode, -erode, 2 * erode, 2 * erode])
                if not fits(x, y, bw, bh):
                    continue
                comp = (labels[y:y + bh, x:x + bw] == i).astype(np.uint8)
                if erode:
                    comp = cv2.dilate(comp, k3, iterations=erode)
                outline = np.concatenate(cv2.findContours(comp, cv2.RETR_EXTERNAL,
                                                          cv2.CHAIN_APPROX_NONE)[0]).reshape(-1, 2)
                fit = near_edge[outline[:, 1] + y, outline[:, 0] + x].mean()
                rows.append((x, y, x + bw, y + bh, comp.mean(), fit))
    for radius in (1, 2):           # closed edge contours, filled
        closed = cv2.dilate(edges, cv2.getStructuringElement(cv2.MORPH_ELLIPSE,
                                                             (2 * radius + 1, 2 * radius + 1)))
        for contour in cv2.findContours(closed, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)[0]:
            x, y, bw, bh = cv2.boundingRect(contour)
            if fits(x, y, bw, bh):
                comp = np.zeros((bh, bw), np.uint8)
                cv2.drawContours(comp, [contour - np.array([x, y])], -1, 1, -1)
                rows.append((x, y, x + bw, y + bh, comp.mean(), 1.0))
    return np.array(rows, np.float32).reshape(-1, 6)


def _objectness(cand: np.ndarray, diff: np.ndarray) -> np.ndarray:
    boxes, fill, edge_fit = cand[:, :4], cand[:, 4], cand[:, 5]
    agree = (iou_matrix(boxes, boxes) > 0.8).sum(axis=1)     # candidates finding the same box
    h, w = diff.shape
    integral = cv2.integral(np.minimum(diff, 80).astype(np.float32) / 80)

    def box_sum(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x1, y1, x2, y2 = (np.clip(np.round(b[:, i]), 0, side).astype(int)
                          for i, side in enumerate((w, h, w, h)))
        s = integral[y2, x2] - integral[y1, x2] - integral[y2, x1] + integral[y1, x1]
        return s, np.maximum((x2 - x1) * (y2 - y1), 1)

    bw, bh = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    ring = boxes + np.stack([-0.1 * bw - 2, -0.1 * bh - 2, 0.1 * bw + 2, 0.1 * bh + 2], axis=1)
    s_in, a_in = box_sum(boxes)
    s_out, a_out = box_sum(ring)
    contrast = s_in / a_in - (s_out - s_in) / np.maximum(a_out - a_in, 1)
    elongation = np.maximum(bw / bh, bh / bw)
    return (fill + edge_fit + np.log(agree) / np.log(50) + contrast
            - np.clip((elongation - 3) / 3, 0, 1))
