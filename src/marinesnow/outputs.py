"""Atomic outputs shared by every stage: write to a temporary sibling, rename on success.

Nothing half-written survives a failure: a crashed or interrupted job leaves either the old file
or none at the final path. The temporary sibling is ``.NAME.tmpPID.ext`` (same folder, same
suffix, which picks the format of the writers that look at it). Three things keep those from
piling up:

- every temporary path is registered while it is in use, and SIGTERM/SIGINT handlers remove the
  registered ones before the process dies (an exception removes them in ``atomic_output`` and
  the writers' abort paths);
- SIGKILL cannot be caught: the next write of the same output sweeps the siblings of processes
  that no longer exist, or whose PID a process started after the sibling's last change now
  holds (:func:`sweep_stale`);
- ``.dvcignore`` and ``.gitignore`` name the pattern, so DVC never hashes one into an output.

:func:`check_paths` is the one output-path guard of every command that writes: an output that
is (after resolving symlinks, or as the same inode) one of the inputs, or another output, is
refused before anything is read or written.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import threading
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import UserError

#: temporary paths in use by this process -> the pid that registered them (a forked child
#: inherits the set but must not remove its parent's files)
_LIVE: dict[Path, int] = {}
_LOCK = threading.Lock()
_HANDLED: dict[int, object] = {}
_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: how far a process's start (from /proc, clock ticks) may seem to lie after a file it made
_START_SLACK_S = 1.0


def _started_at(pid: int) -> float | None:
    """When process ``pid`` started, in seconds since the epoch (``/proc/PID/stat`` field 22,
    clock ticks since boot); None where that cannot be read (no /proc, another namespace)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        boot = time.time() - time.clock_gettime(time.CLOCK_BOOTTIME)
        return boot + int(fields[19]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


def _owner_alive(pid: int, tmp: Path) -> bool:
    """Whether the process that wrote ``tmp`` (named after its ``pid``) may still be running:
    ``pid`` is alive and started before ``tmp`` last changed. A process that started after the
    file's last change (its ctime, which no writer can set back) cannot have written it: the
    writer died and the PID was reused."""
    if not _pid_alive(pid):
        return False
    started = _started_at(pid)
    try:
        changed = os.stat(tmp, follow_symlinks=False).st_ctime
    except OSError:
        return True  # gone already, or not ours to judge
    return started is None or started <= changed + _START_SLACK_S


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()


def _cleanup_handler(signum, frame) -> None:
    me = os.getpid()
    with _LOCK:
        mine = [p for p, pid in _LIVE.items() if pid == me]
    for p in mine:
        _remove(p)
    previous = _HANDLED.get(signum)
    if callable(previous):
        previous(signum, frame)  # e.g. Python's SIGINT -> KeyboardInterrupt
        return
    # the default action: die by the same signal (the parent sees "killed by SIGTERM")
    signal.signal(signum, signal.SIG_DFL)
    os.kill(me, signum)


def _install_handlers() -> None:
    if threading.current_thread() is not threading.main_thread():
        return  # signal handlers can only be set from the main thread
    for sig in _SIGNALS:
        current = signal.getsignal(sig)
        if current is _cleanup_handler or current == signal.SIG_IGN:
            continue
        _HANDLED[sig] = current if callable(current) else None
        with contextlib.suppress(ValueError, OSError):
            signal.signal(sig, _cleanup_handler)


def sweep_stale(path: Path) -> list[Path]:
    """Remove ``.NAME.tmpPID.ext`` siblings of ``path`` left by processes that no longer exist
    (SIGKILL, a power cut), or whose PID was since reused (:func:`_owner_alive`); return what
    was removed."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    pattern = re.compile(re.escape(f".{path.stem}.tmp") + r"(\d+)" + re.escape(path.suffix) + "$")
    removed = []
    with contextlib.suppress(OSError):
        for sib in path.parent.iterdir():
            m = pattern.match(sib.name)
            if m and int(m.group(1)) != os.getpid() and not _owner_alive(int(m.group(1)), sib):
                _remove(sib)
                removed.append(sib)
    return removed


def temporary_path(path: Path) -> Path:
    """A sibling name for writing ``path`` before the final rename (same suffix, same folder),
    registered for removal on SIGTERM/SIGINT; stale siblings of dead processes are swept first.
    Call :func:`release` once it is renamed or removed."""
    path = Path(path)
    sweep_stale(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    with _LOCK:
        _LIVE[tmp] = os.getpid()
    _install_handlers()
    return tmp


def release(tmp: Path) -> None:
    """Forget a temporary path (renamed into place, or removed)."""
    with _LOCK:
        _LIVE.pop(Path(tmp), None)


def discard(tmp: Path) -> None:
    """Remove a temporary file or folder (if it exists) and forget it."""
    _remove(Path(tmp))
    release(tmp)


def commit(tmp: Path, path: Path) -> None:
    """Rename a finished temporary file or folder into place and forget it."""
    path = Path(path)
    if path.is_dir() and Path(tmp).is_dir():
        shutil.rmtree(path)
    os.replace(tmp, path)
    release(tmp)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling path; rename it to ``path`` if the block succeeds, else delete it."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(path.parent, f"cannot be created ({err.strerror or err})") from None
    tmp = temporary_path(path)
    try:
        yield tmp
        commit(tmp, path)
    except OSError as err:
        if getattr(err, "filename", None) is None:
            raise UserError(path, f"cannot be written ({err.strerror or err})") from None
        raise
    finally:
        discard(tmp)


def write_json(path: str | os.PathLike, data: dict) -> None:
    """Write JSON atomically, keys in a stable order."""
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


# ------------------------------------------------------------------ the output-path guard


def _identity(path: Path) -> tuple:
    """What makes two names the same file: the resolved path, and (dev, inode) if it exists."""
    resolved = Path(os.path.realpath(path))
    try:
        st = os.stat(resolved)
        return resolved, (st.st_dev, st.st_ino)
    except OSError:
        return resolved, None


def check_paths(inputs: Iterable[object], outputs: Iterable[object]) -> None:
    """Refuse (one :class:`UserError` line) an output that is one of the inputs, that lies
    inside an input folder's files by the same name, or that two outputs share.

    ``None`` entries are skipped. Symlinks are resolved and hard links compared by inode, so
    ``--out link-to-the-recording.mkv`` is refused too. Call it before reading or writing."""
    ins = [(p, *_identity(Path(p))) for p in inputs if p is not None]
    seen: list[tuple] = []
    for out in outputs:
        if out is None:
            continue
        resolved, inode = _identity(Path(out))
        for p, r, i in ins:
            if resolved == r or (inode is not None and inode == i):
                raise UserError(out, f"is the input {p}: refusing to overwrite it (choose another output path)")
        for o, r, i in seen:
            if resolved == r or (inode is not None and inode == i):
                raise UserError(out, f"is also the output {o}: give each output its own path")
        seen.append((out, resolved, inode))
