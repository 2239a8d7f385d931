"""The compiled CPU kernels: the deformable convolution's sampling (``dcn_cpu.cpp``) and the
selective scan (``scan_cpu.cpp``), forward and backward, one shared library.

Built on first use with the system's C++ compiler (``$CXX``, else ``c++``/``g++``; about two
seconds, no PyTorch headers) into a per-user cache, ``$MARINESNOW_NATIVE_CACHE`` or
``~/.cache/marinesnow/native``, named by the hash of the source, the compiler and the flags, so
a changed source is rebuilt and one build serves every checkout and job. It is written under a
temporary name and renamed, so two jobs building at once never load half a library. Loaded
with ``ctypes``: a plain C ABI, so nothing depends on the PyTorch build it runs beside.

:func:`library` is None where it cannot be had (no compiler, a failed build, or
``MARINESNOW_NATIVE=0``); :mod:`marinesnow.models.deform` then uses its pure PyTorch kernel and
:func:`problem` says why, in one line.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

HERE = Path(__file__).parent
SOURCES = [HERE / "dcn_cpu.cpp", HERE / "scan_cpu.cpp"]
HEADERS = [HERE / "native_parallel.h"]
# No -march=native: the cache may sit on a home directory shared by cluster nodes of different
# CPUs. On an x86-64 CPU with AVX2 and FMA the build adds those two (about 20 % faster here), and
# the name's hash tells the two builds apart; the source also checks the CPU before its own AVX2 code.
FLAGS = ["-O3", "-std=c++17", "-shared", "-fPIC", "-pthread", "-fno-math-errno"]
AVX2_FLAGS = ["-mavx2", "-mfma"]
VERSION = {"ms_dcn_version": 4, "ms_scan_version": 2}  # of the sources this module drives

_problem: str | None = None


def cache_dir() -> Path:
    env = os.environ.get("MARINESNOW_NATIVE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "marinesnow" / "native"


def _cpu_has_avx2() -> bool:
    try:
        flags = next((line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags")), "")
    except OSError:
        return False
    return {"avx2", "fma"} <= set(flags.split())


def flags() -> list[str]:
    """The compiler flags for this CPU."""
    return FLAGS + (AVX2_FLAGS if _cpu_has_avx2() else [])


def _compiler() -> str | None:
    for c in (os.environ.get("CXX"), "c++", "g++", "clang++"):
        if c and shutil.which(c):
            return shutil.which(c)
    return None


def _compiler_id(cxx: str) -> str:
    try:
        return subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return cxx


def build(directory: Path | None = None) -> Path:
    """The shared library for the current source, compiled into ``directory`` unless already
    there; raises RuntimeError (one line) when it cannot be built."""
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler (set CXX, or install g++)")
    src = b"".join(p.read_bytes() for p in SOURCES + HEADERS)
    fl = flags()
    key = hashlib.sha256(src + "\0".join([_compiler_id(cxx), *fl]).encode()).hexdigest()[:16]
    directory = Path(directory or cache_dir())
    lib = directory / f"marinesnow-{key}.so"
    if lib.is_file():
        return lib
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=lib.name + ".", suffix=".tmp", dir=directory)
    os.close(fd)
    try:
        r = subprocess.run([cxx, *fl, *map(str, SOURCES), "-o", tmp], capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            lines = r.stderr.strip().splitlines() or ["(no message)"]
            first = next((ln.strip() for ln in lines if "error" in ln), lines[-1].strip())  # the first error
            raise RuntimeError(f"{Path(cxx).name} failed on {' '.join(p.name for p in SOURCES)}: {first}")
        os.replace(tmp, lib)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return lib


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    p, i64p, i, d = ctypes.c_void_p, ctypes.POINTER(ctypes.c_int64), ctypes.c_int, ctypes.c_double
    for dt in ("f32", "f64"):
        f = getattr(lib, f"ms_dcn_forward_{dt}")
        f.argtypes, f.restype = [i64p, p, i64p, p, p, p, i], None
        r = getattr(lib, f"ms_dcn_forward_raw_{dt}")
        r.argtypes, r.restype = [i64p, p, i64p, p, i64p, p, d, i], None
        b = getattr(lib, f"ms_dcn_backward_{dt}")
        b.argtypes, b.restype = [i64p, p, i64p, p, p, p, p, i64p, p, p, i], None
    f = lib.ms_scan_forward_f32
    f.argtypes, f.restype = [i64p, p, p, p, p, p, p, p, p, p, i], None
    f = lib.ms_scan_backward_f32
    f.argtypes, f.restype = [i64p, p, p, p, p, p, p, p, p, p, p, p, i], None
    for name, want in VERSION.items():
        getattr(lib, name).restype = ctypes.c_int
        if getattr(lib, name)() != want:
            raise RuntimeError(f"{lib._name}: {name}() is {getattr(lib, name)()}, this module drives {want}")
    return lib


@functools.cache
def library() -> ctypes.CDLL | None:
    """The loaded kernel, or None (see :func:`problem`)."""
    global _problem
    if os.environ.get("MARINESNOW_NATIVE", "1") == "0":
        _problem = "MARINESNOW_NATIVE=0"
        return None
    try:
        return _declare(ctypes.CDLL(str(build())))
    except (OSError, RuntimeError, subprocess.SubprocessError) as e:
        _problem = f"{e}".splitlines()[0] if str(e) else type(e).__name__
        return None


def problem() -> str | None:
    """Why :func:`library` is None (after it was called), else None."""
    return _problem
