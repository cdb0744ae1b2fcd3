"""Process-wide allocator tuning for model inference on the CPU (glibc only).

PCPVT-S's first stage makes 20 MB activations (10,000 tokens x 512) several times per forward
pass. By default glibc hands such freed blocks back to the kernel, so the next pass faults
every page in again: a few per cent of WAMF-FPI's latency (benchmarks/bench_models.py). No
library sets glibc's thresholds, so this module does, through ``mallopt`` via ctypes.
"""
from __future__ import annotations

import ctypes

_M_TRIM_THRESHOLD = -1  # glibc <malloc.h>
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's upper limit on 64-bit systems
TRIM_THRESHOLD = 1024 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Serve blocks up to 32 MiB from the heap and keep up to 1 GiB of freed heap for reuse.
    Returns whether the C library accepted both settings (False where it has no ``mallopt``,
    e.g. macOS or Windows: nothing is changed there)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the process's own symbols: libc's on Linux
    except (OSError, AttributeError, TypeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
