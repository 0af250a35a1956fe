"""The WRS-like scene: a side view of a room with furniture and about five objects on it.

Places are furniture surfaces: "shelf/1" (bottom) to "shelf/3" (top), "table", and a "sink" or
a "cabinet". Objects stand on a surface; things in the sink are partly hidden by its front.
ER is planted by standing one object in front of another; IVI by a thin pen or battery.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..synth import texture
from .catalog import CATALOG, KINDS
from .compose import Stage
from .draw import paint_rects
from .sprites import object_sprite
from .tabletop import _pick, choose_objects
from .world import SceneObject, SynthScene, settle

NEAR_SHARE = 0.04     # "next to" distance, as a share of the width
WIDTH, HEIGHT = 640, 480
SCALE = 0.85
THIN = tuple(k for k in KINDS if CATALOG[k].thin)
ROOM_KINDS = tuple(k for k in KINDS if k not in THIN)
P_ER, P_IVI = 0.2, 0.2
WALLS = ((224, 216, 198), (212, 214, 216), (198, 212, 224), (206, 218, 202), (230, 226, 220))
WOODS = ((164, 120, 80), (128, 90, 58), (186, 160, 124), (226, 222, 214))


@dataclass
class Surface:
    place: str
    x1: float
    x2: float
    y: float                 # where bottoms rest
    headroom: float          # tallest thing that fits


def _wood(rng: np.random.Generator) -> np.ndarray:
    return np.array(WOODS[int(rng.integers(len(WOODS)))], np.float32) * rng.uniform(0.92, 1.06)


def _shelf(rng, img, x, w, floor) -> list[Surface]:
    h = rng.uniform(250, 300)
    top = floor - h
    wood = _wood(rng)
    paint_rects(img, [(x, top, x + w, floor)], wood * 0.62)                 # back panel
    boards = np.linspace(floor - 14, top, 4)
    paint_rects(img, [(x, floor - 14, x + w, floor)], wood * 0.8)           # plinth
    out = []
    for k, y in enumerate(boards):
        paint_rects(img, [(x, y, x + w, y + 7)], wood * 1.05)
        paint_rects(img, [(x, y, x + w, y + 1.5)], np.minimum(wood * 1.25, 255))
        if k < 3:
            paint_rects(img, [(x + 8, boards[k + 1] + 7, x + w - 8, boards[k + 1] + 13)],
                        np.zeros(3, np.float32), 0.18)                       # shade under a board
            out.append(Surface(f"shelf/{k + 1}", x + 12, x + w - 12, y + 1,
                               y - boards[k + 1] - 7 - 5))
    paint_rects(img, [(x - 4, top - 4, x + 5, floor), (x + w - 5, top - 4, x + w + 4, floor)],
                wood * 0.9)                                                  # side panels
    return out


def _table(rng, img, x, w, floor) -> list[Surface]:
    y = floor - rng.uniform(105, 125)
    wood = _wood(rng)
    paint_rects(img, [(x + 22, y + 8, x + 30, floor - 10), (x + w - 30, y + 8, x + w - 22,
                                                             floor - 10)], wood * 0.55)
    paint_rects(img, [(x + 6, y + 8, x + 16, floor + 3), (x + w - 16, y + 8, x + w - 6,
                                                          floor + 3)], wood * 0.85)
    paint_rects(img, [(x + 3, y - 9, x + w - 3, y + 1)], np.minimum(wood * 1.18, 255))
    paint_rects(img, [(x, y, x + w, y + 9)], wood)
    paint_rects(img, [(x, y + 8, x + w, y + 9.5)], wood * 0.6)
    return [Surface("table", x + 10, x + w - 10, y - 2, 220)]


def _cabinet(rng, img, x, w, floor) -> list[Surface]:
    y = floor - rng.uniform(85, 105)
    wood = _wood(rng)
    paint_rects(img, [(x, y + 6, x + w, floor)], wood * 0.92)
    n = int(rng.integers(2, 4))
    step = (floor - y - 14) / n
    for k in range(n):
        y1 = y + 10 + k * step
        paint_rects(img, [(x + 5, y1, x + w - 5, y1 + step - 4)], wood * 0.75, 1.0, r=2, ring=1.5)
        paint_rects(img, [(x + w / 2 - 12, y1 + step / 2 - 4, x + w / 2 + 12, y1 + step / 2)],
                    np.full(3, 70, np.float32))
    paint_rects(img, [(x - 3, y - 7, x + w + 3, y + 6)], wood * 1.1)
    return [Surface("cabinet", x + 8, x + w - 8, y - 2, 220)]


def _sink(rng, img, x, w, floor) -> tuple[list[Surface], list[tuple]]:
    """The sink's cabinet and counter front are drawn after the objects (they hide the
    basin's contents), so this returns them as rects to paint later."""
    y = floor - rng.uniform(120, 135)
    body = np.array([232, 232, 228], np.float32) * rng.uniform(0.9, 1.0)
    stone = np.array([150, 152, 156], np.float32) * rng.uniform(0.85, 1.15)
    paint_rects(img, [(x, y - 10, x + w, y)], np.minimum(stone * 1.25, 255))      # top face
    bx1, bx2 = x + 0.2 * w, x + 0.8 * w
    paint_rects(img, [(bx1, y - 9, bx2, y - 1)], stone * 0.6, r=3)               # basin
    tap = np.array([190, 192, 198], np.float32)
    cx = (bx1 + bx2) / 2
    paint_rects(img, [(cx - 3, y - 44, cx + 3, y - 9), (cx - 3, y - 46, cx + 16, y - 40)], tap)
    paint_rects(img, [(cx + 12, y - 42, cx + 16, y - 34)], tap * 0.9)
    front = [((x - 4, y, x + w + 4, y + 10), stone),
             ((x, y + 10, x + w, floor), body)]
    doors = [(x + 6, y + 16, x + w / 2 - 3, floor - 8), (x + w / 2 + 3, y + 16, x + w - 6,
                                                         floor - 8)]
    front += [(d, body * 0.8) for d in doors]
    return [Surface("sink", bx1 + 4, bx2 - 4, y + 8, 220)], front


def _background(rng) -> tuple[np.ndarray, float]:
    floor = HEIGHT * rng.uniform(0.78, 0.83)
    img = np.empty((HEIGHT, WIDTH, 3), np.float32)
    wall = np.array(WALLS[int(rng.integers(len(WALLS)))], np.float32) * rng.uniform(0.92, 1.03)
    fy = int(floor)
    img[:fy] = texture.wall(rng, fy, WIDTH, wall)
    wood = np.array(WOODS[int(rng.integers(3))], np.float32) * rng.uniform(0.8, 1.0)
    img[fy:] = texture.wood(rng, HEIGHT - fy, WIDTH, wood, plank=int(rng.integers(10, 16)))
    img[fy:] *= np.linspace(0.8, 1.05, HEIGHT - fy, dtype=np.float32)[:, None, None]
    paint_rects(img, [(0, floor - 12, WIDTH, floor)], np.full(3, 238, np.float32))
    paint_rects(img, [(0, floor - 1, WIDTH, floor + 2)], np.zeros(3, np.float32), 0.3)
    if rng.random() < 0.6:                                   # a picture on the wall
        px, py = rng.uniform(40, WIDTH - 160), rng.uniform(20, 60)
        pw, ph = rng.uniform(70, 120), rng.uniform(50, 80)
        paint_rects(img, [(px, py, px + pw, py + ph)], np.full(3, 60, np.float32) *
                    rng.uniform(0.6, 1.6))
        paint_rects(img, [(px + 5, py + 5, px + pw - 5, py + ph - 5)],
                    np.array(WALLS[int(rng.integers(len(WALLS)))], np.float32) * 0.8)
    return img, floor


def render(rng: np.random.Generator) -> SynthScene:
    img, floor = _background(rng)
    pieces = ["shelf", "table", "sink" if rng.random() < 0.5 else "cabinet"]
    rng.shuffle(pieces)
    widths = {"shelf": rng.uniform(150, 185), "table": rng.uniform(160, 205),
              "sink": rng.uniform(145, 175), "cabinet": rng.uniform(125, 160)}
    spare = WIDTH - sum(widths[p] for p in pieces)
    gaps = rng.dirichlet(np.ones(len(pieces) + 1)) * spare
    surfaces: list[Surface] = []
    front: list[tuple] = []
    x = gaps[0]
    for k, piece in enumerate(pieces):
        w = widths[piece]
        paint_rects(img, [(x - 6, floor - 4, x + w + 10, floor + 7)], np.zeros(3, np.float32),
                    0.22, r=5)                                    # its shadow on the floor
        if piece == "shelf":
            surfaces += _shelf(rng, img, x, w, floor)
        elif piece == "table":
            surfaces += _table(rng, img, x, w, floor)
        elif piece == "cabinet":
            surfaces += _cabinet(rng, img, x, w, floor)
        else:
            found, front = _sink(rng, img, x, w, floor)
            surfaces += found
        x += w + gaps[k + 1]
    surfaces.sort(key=lambda s: (s.place.split("/")[0] != "shelf", s.place))
    places = tuple(s.place for s in surfaces)
    by_place = {s.place: s for s in surfaces}

    objects = choose_objects(rng, places, int(rng.integers(2, 5)),
                             1 if rng.random() < 0.75 else 0, ROOM_KINDS)
    wants: list[str | None] = [None] * len(objects)
    if rng.random() < P_IVI:
        kind, colour, pattern, _ = _pick(rng, THIN)
        objects.append(SceneObject(kind, colour, pattern, "small", str(rng.choice(places))))
        wants.append("IVI")
    if rng.random() < P_ER and objects:
        kind, colour, pattern, size = _pick(rng, ROOM_KINDS)
        objects.append(SceneObject(kind, colour, pattern, size, objects[0].place))
        wants.append("ER")
    stage = Stage(img)
    placed: list[SceneObject] = []
    hints: list[tuple[int, int, int, int]] = []
    drawn: list[int] = []
    spans: dict[str, list[tuple[float, float]]] = {p: [] for p in places}
    for obj, want in zip(objects, wants, strict=True):
        scale = SCALE * (0.5 if want == "IVI" else 1.0)
        sprite = object_sprite(rng, obj.kind, obj.colour, obj.pattern, obj.size, scale, "side")
        h, w = sprite.alpha.shape
        options = [obj.place] + [str(p) for p in rng.permutation(places) if p != obj.place]
        spot = None
        for place in options if want != "ER" else options[:1]:
            s = by_place[place]
            if h > s.headroom or w > s.x2 - s.x1:
                continue
            spot = _free_x(rng, s, w, spans[place], overlap=want == "ER")
            if spot is not None:
                obj.place = place
                break
        if spot is None:
            continue
        s = by_place[obj.place]
        bottom = s.y + (3 if want == "ER" else 0)
        p = stage.place(sprite, spot, bottom - h / 2)
        stage.contact_shadow(spot - w / 2, spot + w / 2, bottom, 0.35)
        stage.draw(p, len(placed))
        spans[obj.place].append((spot - w / 2, spot + w / 2))
        placed.append(obj)
        hints.append(p.bounds())
        drawn.append(int(p.solid().sum()))
    for rect, colour in front:
        mask = np.zeros(img.shape[:2], np.float32)
        paint_rects(mask[..., None], [rect], np.ones(1, np.float32))
        stage.cover(mask, colour)
    objects = settle(stage, placed, hints, drawn)
    for obj in objects:
        obj.dest = str(rng.choice([p for p in places if p != obj.place]))
    image = texture.camera(rng, stage.image, warmth=rng.uniform(-0.02, 0.04),
                           noise=rng.uniform(0.8, 1.6))
    return SynthScene("room", image, objects, places, near=NEAR_SHARE * WIDTH)


def _free_x(rng: np.random.Generator, s: Surface, w: float, taken: list[tuple[float, float]],
            overlap: bool) -> float | None:
    """A centre x on surface `s` for something `w` wide: clear of `taken` spans by 4 px, or,
    with `overlap`, covering 30-60 % of one of them (standing in front of it)."""
    for _ in range(20):
        if overlap:
            if not taken:
                return None
            a, b = taken[int(rng.integers(len(taken)))]
            side = rng.choice([-1, 1])
            shift = (b - a) * rng.uniform(0.4, 0.7)
            cx = (a + b) / 2 + side * (shift + w / 2 - (b - a) / 2)
        else:
            cx = rng.uniform(s.x1 + w / 2, s.x2 - w / 2)
        if cx - w / 2 < s.x1 or cx + w / 2 > s.x2:
            continue
        if overlap or all(cx + w / 2 + 4 <= a or cx - w / 2 - 4 >= b for a, b in taken):
            return cx
    return None
