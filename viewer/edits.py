"""The candidate set a user edits on the page: boxes drawn, moved or deleted, and the proposals
the scene came with kept to restore. Viser-free, so every rule is tested without a browser.

An edit gives a new box list; the page then rescans the scene with it (Session.load) and
rescores, so every number shown comes from the model, never from a patched table. Precomputed
region features belong to the boxes they were computed for: a scene that carries them can lose
boxes (their rows go too) but cannot gain or move one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core_model.data.scene import MAX_REGIONS, Scene

MIN_SIDE = 4.0      # pixels: a smaller drag is a slip, not a box


class EditError(ValueError):
    """An edit the candidate set refuses; it stays as it was."""


@dataclass
class CandidateEdits:
    original: Scene
    boxes: np.ndarray                       # [N, 4] xyxy image pixels, as the page scores them
    features: np.ndarray | None             # rows of `original.features` still in the set
    drawn: int = 0                          # boxes the user added

    @classmethod
    def of(cls, scene: Scene) -> CandidateEdits:
        features = None if scene.features is None else np.array(scene.features)
        return cls(scene, np.array(scene.boxes, np.float32), features)

    @property
    def edited(self) -> bool:
        return self.drawn > 0 or not np.array_equal(self.boxes, self.original.boxes)

    def scene(self) -> Scene:
        """The scene to score: the original image with the current boxes."""
        return Scene(boxes=self.boxes, image=self.original.image, features=self.features,
                     width=self.original.width, height=self.original.height)

    def clip(self, box) -> np.ndarray:
        """A box from two corners in any order, clipped to the image; a sliver is refused."""
        x1, y1, x2, y2 = (float(v) for v in box)
        w, h = self.original.width, self.original.height
        b = np.array([min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)], np.float64)
        b[[0, 2]] = b[[0, 2]].clip(0, w)
        b[[1, 3]] = b[[1, 3]].clip(0, h)
        if b[2] - b[0] < MIN_SIDE or b[3] - b[1] < MIN_SIDE:
            raise EditError(f"a box needs at least {MIN_SIDE:g} x {MIN_SIDE:g} pixels inside "
                            f"the {w} x {h} image; this drag gave {b[2] - b[0]:.0f} x "
                            f"{b[3] - b[1]:.0f}")
        return b.astype(np.float32)

    def _refuse_new_geometry(self, what: str) -> None:
        if self.features is not None:
            raise EditError(f"this scene's region features were computed outside tdu for its "
                            f"boxes; a {what} box would have none (delete and restore work)")

    def add(self, box) -> int:
        """Append a drawn box; returns its region index."""
        self._refuse_new_geometry("drawn")
        if len(self.boxes) >= MAX_REGIONS:
            raise EditError(f"a scene takes at most {MAX_REGIONS} regions: delete one first")
        self.boxes = np.vstack([self.boxes, self.clip(box)[None]])
        self.drawn += 1
        return len(self.boxes) - 1

    def move(self, k: int, box) -> None:
        """Give region k a new box (moved or resized)."""
        self._check(k)
        self._refuse_new_geometry("moved")
        self.boxes = self.boxes.copy()
        self.boxes[k] = self.clip(box)

    def delete(self, k: int) -> None:
        self._check(k)
        if len(self.boxes) == 1:
            raise EditError("the scene's last box cannot be deleted: draw another first")
        self.boxes = np.delete(self.boxes, k, axis=0)
        if self.features is not None:
            self.features = np.delete(self.features, k, axis=0)

    def replace_all(self, boxes) -> None:
        """Every box at once (a regions file loaded on the page), each clipped and checked."""
        self._refuse_new_geometry("loaded")
        clipped = np.stack([self.clip(b) for b in np.asarray(boxes, np.float64).reshape(-1, 4)])
        if not 0 < len(clipped) <= MAX_REGIONS:
            raise EditError(f"a scene takes 1 to {MAX_REGIONS} regions; got {len(clipped)}")
        self.boxes, self.drawn = clipped, len(clipped)

    def restore(self) -> None:
        """Back to the boxes the scene came with."""
        fresh = CandidateEdits.of(self.original)
        self.boxes, self.features, self.drawn = fresh.boxes, fresh.features, 0

    def _check(self, k: int) -> None:
        if not 0 <= k < len(self.boxes):
            raise EditError(f"no region {k}: the scene has regions 0 to {len(self.boxes) - 1}")
