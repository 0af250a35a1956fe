"""Give freed memory back to the system: glibc's malloc policy for long-running commands.

Scoring allocates large temporaries (activations of a chunk of candidates, attention maps,
pictures). glibc serves blocks over its mmap threshold with mmap and returns them on free, but
it raises that threshold each time such a block is freed, so later temporaries of the same size
come from the heap, where freed memory stays in the process: the viewer grew from 322 to 928 MB
in a minute of typing and `tdu record` by 3-6 MB a sample while Python's own heap stayed at
28 MB. A fixed threshold (what MALLOC_MMAP_THRESHOLD_=131072 does, which must be set before the
process starts) keeps every large block on mmap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_MMAP_THRESHOLD = -3      # glibc's mallopt parameter numbers (malloc.h)
MMAP_THRESHOLD_BYTES = 128 * 1024


def return_freed_memory() -> bool:
    """Fix glibc's mmap threshold; False where the C library is not glibc (nothing to do)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))
