"""How many torch threads to use: the cores this process may run on that no other job holds.

Two threads scored 1.44-1.59x faster than one when the second core was idle, and an update
took 20x longer when both threads fought another job for two cores (docs/benchmarks.md).
"""

from __future__ import annotations

import os
from pathlib import Path


def free_cores() -> int:
    """Cores this process may run on (its affinity, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS and Windows have no affinity call
        return max(1, os.cpu_count() or 1)


def busy_cores() -> int:
    """Cores other jobs hold: the 1-minute load average, but no more than the tasks runnable
    right now besides this one (/proc/loadavg), since the average still counts, for a minute,
    a job that has just ended."""
    load = os.getloadavg()[0]
    try:
        runnable = int(Path("/proc/loadavg").read_text().split()[3].split("/")[0]) - 1
    except (OSError, IndexError, ValueError):
        runnable = round(load)
    return max(0, min(round(load), runnable))


def idle_cores() -> int:
    """Available cores minus those other jobs keep busy, at least one."""
    return max(1, free_cores() - busy_cores())


def choose_threads() -> tuple[int, str]:
    """(threads, why) for a command that did not get --threads."""
    cores, busy = free_cores(), busy_cores()
    threads = max(1, cores - busy)
    return threads, (f"{threads} of {cores} available cores ({busy} busy with other jobs; "
                     f"load average {os.getloadavg()[0]:.2f})")
