"""Scoring work from every browser tab, served in turn, newest instruction first.

A tab that types fast must neither make the others wait behind its backlog nor see the ranking
of a half-typed text after its last key: each tab has at most one queued job (a newer one
replaces it and keeps the tab's place in line), tabs are served round-robin, and one tab's jobs
never run two at a time.
"""

from __future__ import annotations

import threading
import traceback
from collections import OrderedDict
from collections.abc import Callable, Hashable


class ScoringQueue:
    def __init__(self, workers: int):
        self._pending: OrderedDict[Hashable, Callable[[], None]] = OrderedDict()
        self._running: set[Hashable] = set()
        self._cond = threading.Condition()
        self._stopped = False
        self._threads = [threading.Thread(target=self._work, name=f"tdu-scoring-{i}",
                                          daemon=True) for i in range(max(1, workers))]
        for thread in self._threads:
            thread.start()

    def submit(self, tab: Hashable, job: Callable[[], None]) -> None:
        """Queue `job` for `tab`, dropping the tab's job that has not started yet."""
        with self._cond:
            if not self._stopped:
                self._pending[tab] = job   # an existing key keeps its place in the line
                self._cond.notify()

    def cancel(self, tab: Hashable) -> None:
        with self._cond:
            self._pending.pop(tab, None)

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._pending.clear()
            self._cond.notify_all()
        for thread in self._threads:
            thread.join(timeout=5)

    def _next(self) -> Hashable | None:
        return next((tab for tab in self._pending if tab not in self._running), None)

    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._stopped and (tab := self._next()) is None:
                    self._cond.wait()
                if self._stopped:
                    return
                job = self._pending.pop(tab)
                self._running.add(tab)
            try:
                job()
            except Exception:  # one tab's failure must not stop the others' scoring
                traceback.print_exc()
            finally:
                with self._cond:
                    self._running.discard(tab)
                    self._cond.notify_all()
