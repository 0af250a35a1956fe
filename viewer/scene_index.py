"""What the dataset page's filters and sorts read off every scene at once: each sample's top-1
outcome, margin and first suggested category, from one scoring of each (image, instruction).

A sample's own page scores only the sample shown; filtering by "top-1 wrong" needs every scene,
so one SceneIndex per app scores them all in a background thread, taking the app's scoring lock
one scene at a time so that a tab's stepping waits for at most one scene; and a page that steps
`hold`s it for HOLD_S, so that while a user steps the index scores only in the pauses (on two
cores the two would otherwise halve each other's speed). The scoring is the
page's own (Scorer.score without attention maps, on a scene DataSource builds), so a p here is
the p the page shows for that sample. Nothing here knows about viser.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from core_model.scoring.predictions import top1
from recordings.suggest import suggest

from .samples import DataSource

log = logging.getLogger(__name__)
HOLD_S = 0.5     # how long the index waits after a page's step before it scores again


@dataclass(frozen=True)
class Facts:
    """One sample as its scene's scoring sees it."""

    p: float                  # the candidate's p, as the page computes it
    right: bool               # the scene's top-1 outcome (core_model's `top1`)
    margin: float             # p minus the best other region's p; < 0: another region beats it
    category: str | None      # a failure's first suggested category; None for the others


def margin(probs: np.ndarray, candidate: int) -> float:
    """The candidate's p minus the highest p of any other region of the scene (a scene of one
    region: its p, as if the others were all 0)."""
    probs = np.asarray(probs, dtype=np.float64)
    others = np.delete(probs, candidate)
    return float(probs[candidate] - (others.max() if len(others) else 0.0))


class SceneIndex:
    """Facts of every prediction of a DataSource, filled in scene by scene (`run` here, or
    `start` in a thread); `facts[i]` is None until sample i's scene is scored."""

    def __init__(self, source: DataSource, scoring_lock: threading.Lock):
        self.source, self.scoring_lock = source, scoring_lock
        scenes: dict[str, dict[str, list[int]]] = {}
        for i, r in enumerate(source.predictions):
            scenes.setdefault(r.image_file, {}).setdefault(r.instruction, []).append(i)
        self.images = scenes
        self.total = sum(len(by_text) for by_text in scenes.values())
        self.done = 0
        self.error: str | None = None
        self.facts: list[Facts | None] = [None] * len(source.predictions)
        self.listeners: list[Callable[[], None]] = []
        self.stopping = threading.Event()
        self.held_until = 0.0
        self.thread: threading.Thread | None = None

    @property
    def complete(self) -> bool:
        return self.done == self.total

    @property
    def progress(self) -> str:
        """How far it is, in words the page shows."""
        text = f"top-1 for {self.done} of {self.total} scenes"
        return text + (f" (stopped: {self.error})" if self.error else "")

    def start(self) -> None:
        """Score the rest in a daemon thread (`stop` ends it after the scene it is on)."""
        self.thread = threading.Thread(target=self._run_safely, name="tdu-scene-index",
                                       daemon=True)
        self.thread.start()

    def stop(self) -> None:
        self.stopping.set()
        if self.thread is not None:
            self.thread.join(timeout=30)

    def hold(self, seconds: float = HOLD_S) -> None:
        """A page is busy: score no new scene for `seconds` (later holds extend it)."""
        self.held_until = max(self.held_until, time.monotonic() + seconds)

    def _wait_for_pages(self) -> None:
        while not self.stopping.is_set() and time.monotonic() < self.held_until:
            self.stopping.wait(min(0.05, max(0.0, self.held_until - time.monotonic())))

    def listen(self, fn: Callable[[], None]) -> None:
        """Call fn (from the index's thread) after each scene."""
        self.listeners.append(fn)

    def unlisten(self, fn: Callable[[], None]) -> None:
        if fn in self.listeners:
            self.listeners.remove(fn)

    def _run_safely(self) -> None:
        try:
            self.run()
        except Exception as exc:   # said on every page; the filters that need it stay refused
            self.error = f"{type(exc).__name__}: {exc}"
            self._notify()

    def run(self) -> None:
        """Score every scene not scored yet, one image's regions prepared once."""
        preds = self.source.predictions
        for by_text in self.images.values():
            if self.stopping.is_set():
                return
            if all(self.facts[m[0]] is not None for m in by_text.values()):
                continue
            self._wait_for_pages()
            first = preds[next(iter(by_text.values()))[0]]
            scene = self.source.scene(first)
            with self.scoring_lock:
                prepared = self.source.scorer.prepare(scene)
            for instruction, members in by_text.items():
                if self.stopping.is_set():
                    return
                if self.facts[members[0]] is not None:    # scored by an earlier run
                    continue
                self._wait_for_pages()
                with self.scoring_lock:
                    result = self.source.scorer.score(prepared, instruction)
                for i in members:
                    self.facts[i] = self._facts(preds[i], scene.boxes, result)
                self.done += 1
                self._notify()

    def _facts(self, pred, boxes: np.ndarray, result) -> Facts:
        probs = result.probs
        category = (suggest(pred, boxes, probs, result.encoding,
                            self.source.gt_boxes(pred))[0].category
                    if pred.is_failure else None)
        return Facts(p=float(probs[pred.cand_idx]),
                     right=top1(probs, boxes, pred.target_box).correct,
                     margin=margin(probs, pred.cand_idx), category=category)

    def _notify(self) -> None:
        """Tell every listener; one that fails (a closed tab) is logged, the scoring goes on."""
        for fn in list(self.listeners):
            try:
                fn()
            except Exception:
                log.exception("a SceneIndex listener failed")
