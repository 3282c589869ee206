"""Keep freed memory for reuse (glibc): a solver run makes temporaries of 0.1-10 MB (stacks of
step matrices), and with glibc's default thresholds each is handed back to the system when freed
and faulted in again, page by page, on the next run: a fifth of a Fig. 1 run's CPU time
(docs/performance.md, "Memory allocator"). Other C libraries are left as they are."""

from __future__ import annotations

import ctypes

# mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 << 20  # blocks up to this size come from the heap, not fresh mappings
TRIM_THRESHOLD_BYTES = 64 << 20  # free memory kept at the top of the heap


def reuse_freed_memory() -> bool:
    """Set glibc's thresholds so that freed blocks up to 32 MB stay in the process for the next
    allocation; False where the C library has no ``mallopt`` (not glibc)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the C library the interpreter is linked with
    except (OSError, AttributeError, TypeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
