"""Process settings for running the model on the CPU."""

from __future__ import annotations

import ctypes


def keep_freed_memory() -> None:
    """Ask glibc to keep freed memory for reuse instead of returning it to the system.

    By default glibc serves every block above its mmap threshold (at most 32 MB) with a fresh
    mapping and unmaps it when freed, so each of the model's large full-frame temporaries (a
    640×384 frame's deformable-convolution columns are ~35 MB) is paid for again in page faults
    on zeroed pages. Keeping them (no mmap, a 1 GiB trim threshold) measured 15-20% faster per
    enhanced tile, and 1.5x per full-frame validation item in training (2.8 s to 1.9 s of CPU at
    640×360, the page faults' 0.85 s of system time gone). Results are bit-identical; the peak
    memory is what it was (freed blocks are reused, not returned). A no-op where libc is not glibc.
    On this VM (glibc 2.36, the kernel's DAMON reclaim running) a freed block of ≥ 20 MiB was still
    faulted in afresh on some passes though glibc no longer maps it (tests/models/test_runtime.py
    checks the part that is ours: no own mapping); not understood, so 2K frames may gain less.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4
        libc.mallopt(M_MMAP_MAX, 0)
        libc.mallopt(M_TRIM_THRESHOLD, 1 << 30)
    except (OSError, AttributeError):
        pass
