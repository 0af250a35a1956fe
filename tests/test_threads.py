"""Threads follow the cores that are free: all of them on an idle machine, one beside a job."""

import os

import pytest

from core_model import threads


@pytest.mark.parametrize("cores, load, want", [(2, 0.1, 2), (2, 1.2, 1), (2, 3.5, 1),
                                               (8, 2.6, 5)])
def test_threads_are_the_cores_no_other_job_holds(monkeypatch, cores, load, want):
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(cores)))
    monkeypatch.setattr(os, "getloadavg", lambda: (load, load, load))
    n, why = threads.choose_threads()
    assert n == want and f"{want} of {cores} available cores" in why
