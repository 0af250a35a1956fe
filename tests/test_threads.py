"""Threads follow the cores that are free: all of them on an idle machine, one beside a job."""

import os
from pathlib import Path

import pytest

from core_model.runtime import threads


@pytest.mark.parametrize("cores, load, runnable, want", [
    (2, 0.1, 1, 2),      # idle
    (2, 1.2, 2, 1),      # another job runs
    (2, 3.5, 5, 1),      # several: still one thread
    (8, 2.6, 4, 5),
    (2, 1.4, 1, 2),      # the average still counts a job that has just ended
])
def test_threads_are_the_cores_no_other_job_holds(monkeypatch, cores, load, runnable, want):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cores)))
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))
    real = Path.read_text
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: (
        f"{load} {load} {load} {runnable}/200 12345\n" if str(self) == "/proc/loadavg"
        else real(self, *a, **k)))
    n, why = threads.choose_threads()
    assert n == want and f"{want} of {cores} available cores" in why
