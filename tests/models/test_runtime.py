"""keep_freed_memory: the model's large temporaries come from the heap, where a freed block is
kept for reuse, not from a fresh mapping that is unmapped when freed (page faults on every pass)."""

from __future__ import annotations

import subprocess
import sys

import pytest

CHILD = """
import ctypes, sys, torch
class Mallinfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Mallinfo2
if sys.argv[1] == "keep":
    from marinesnow.models.runtime import keep_freed_memory
    keep_freed_memory()
before = libc.mallinfo2().hblkhd
t = torch.empty(36 << 18)  # 36 MiB, the size of a 640x384 frame's deformable-convolution columns
t.fill_(1.0)
print(libc.mallinfo2().hblkhd - before)
"""


def mapped(mode: str) -> int:
    """Bytes glibc serves from mappings of their own for one 36 MiB tensor."""
    r = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, timeout=120, check=True)
    return int(r.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_large_temporaries_come_from_the_heap_not_from_their_own_mapping():
    try:
        default = mapped("default")
    except subprocess.CalledProcessError as err:  # no mallinfo2 (glibc < 2.33, musl)
        pytest.skip(f"glibc's mallinfo2 is not available: {err.stderr.strip().splitlines()[-1]}")
    assert default >= 36 << 20  # glibc's default: a mapping of its own, unmapped when freed
    assert mapped("keep") == 0
