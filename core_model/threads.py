"""How many torch threads to use: the cores this process may run on that no other job holds.

Two threads scored 1.44-1.59x faster than one when the second core was idle, and an update
took 20x longer when both threads fought another job for two cores (docs/benchmarks.md).
"""

from __future__ import annotations

import os


def free_cores() -> int:
    """Cores this process may run on (its affinity, not the machine's count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS and Windows have no affinity call
        return max(1, os.cpu_count() or 1)


def idle_cores() -> int:
    """Available cores minus those other jobs keep busy (the 1-minute load average, read
    before this process does any work), at least one."""
    return max(1, free_cores() - round(os.getloadavg()[0]))


def choose_threads() -> tuple[int, str]:
    """(threads, why) for a command that did not get --threads."""
    cores, load = free_cores(), os.getloadavg()[0]
    threads = idle_cores()
    return threads, f"{threads} of {cores} available cores (load average {load:.2f})"
