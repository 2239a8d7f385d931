"""The one temp-file helper and the one output-path guard (marinesnow.outputs)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from marinesnow.errors import UserError
from marinesnow.outputs import atomic_output, check_paths, sweep_stale, temporary_path


def test_check_paths_refuses_an_output_that_is_an_input_or_another_output(tmp_path):
    src = tmp_path / "rec.mp4"
    src.write_bytes(b"footage")
    link = tmp_path / "link.mp4"
    link.symlink_to(src)
    hard = tmp_path / "hard.mp4"
    os.link(src, hard)
    for out in (src, link, hard, tmp_path / "sub" / ".." / "rec.mp4"):
        with pytest.raises(UserError, match="is the input"):
            check_paths([src], [out])
    with pytest.raises(UserError, match="is also the output"):
        check_paths([src], [tmp_path / "a.mkv", tmp_path / "a.mkv"])
    check_paths([src, None], [tmp_path / "a.mkv", None, tmp_path / "a.json"])
    assert src.read_bytes() == b"footage"


def test_a_stale_temp_of_a_dead_process_is_swept_on_the_next_write(tmp_path):
    out = tmp_path / "clip.mkv"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".clip.tmp{dead}.mkv"
    stale.write_bytes(b"half")
    alive = tmp_path / f".clip.tmp{os.getppid()}.mkv"  # a live process's: left alone
    alive.write_bytes(b"busy")
    other = tmp_path / f".other.tmp{dead}.mkv"  # another output's: not this write's business
    other.write_bytes(b"x")
    with atomic_output(out) as tmp:
        tmp.write_bytes(b"done")
    assert out.read_bytes() == b"done"
    assert not stale.exists() and alive.exists() and other.exists()
    assert sweep_stale(tmp_path / "other.mkv") == [other]


def test_a_stale_temp_whose_pid_was_reused_by_a_live_process_is_swept(tmp_path):
    """A killed writer's PID, reused by a process started after the temp file last changed:
    that process cannot have written it. PIDs are handed out in order, so temp names for the
    next PIDs are made first, and then a process is started that takes one of them."""
    last = int(open("/proc/sys/kernel/ns_last_pid").read())
    pids = range(last + 1, last + 400)
    if pids[-1] >= int(open("/proc/sys/kernel/pid_max").read()):
        pytest.skip("the next PIDs wrap around")
    for pid in pids:
        (tmp_path / f".clip.tmp{pid}.mkv").write_bytes(b"half")
    time.sleep(1.5)  # past the slack between a process's start and its files
    sleeper = subprocess.Popen(["sleep", "60"])
    try:
        if sleeper.pid not in pids:
            pytest.skip(f"other processes took PIDs {last + 1}..{pids[-1]}")
        reused = tmp_path / f".clip.tmp{sleeper.pid}.mkv"
        own = tmp_path / f".clip.tmp{os.getppid()}.mkv"  # a live process's, written after it started: kept
        own.write_bytes(b"busy")
        live = _live_ids()  # just before the sweep
        removed = sweep_stale(tmp_path / "clip.mkv")
        assert sleeper.poll() is None and reused in removed and not reused.exists()
        assert own.exists() and own not in removed
        # what is left: files of processes that took a PID while they were being made (other
        # users of this machine), started before their file, so possibly its writer. They were
        # alive when the sweep began (not necessarily now: a short job beside this test may have
        # ended since, which made the check "alive now" fail under a parallel make report), or
        # threads: a thread's ID answers kill(0) and /proc/ID like a process, but /proc lists
        # only processes (a parallel make report's torch threads failed the check)
        left = [int(p.name.split("tmp")[1].split(".")[0]) for p in tmp_path.iterdir() if p != own]
        assert set(left) <= live, sorted(set(left) - live)
    finally:
        sleeper.kill()
        sleeper.wait()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_removes_the_temp_files_being_written(tmp_path, sig):
    script = textwrap.dedent(f"""
        import signal, sys, time
        # as in a foreground process: a job started with `&` by a non-interactive shell (nohup
        # make test &) inherits SIGINT ignored, and atomic_output rightly keeps an ignored signal
        signal.signal(signal.SIGINT, signal.default_int_handler)
        from marinesnow.outputs import atomic_output
        with atomic_output({str(tmp_path / "out.bin")!r}) as tmp:
            tmp.write_bytes(b"partial")
            print(tmp, flush=True)
            time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tmp = p.stdout.readline().strip()
    assert os.path.exists(tmp)
    p.send_signal(sig)
    p.wait(timeout=30)
    assert p.returncode != 0
    assert sorted(os.listdir(tmp_path)) == []


def test_an_ignored_sigint_stays_ignored(tmp_path):
    """A background job (``cmd &`` in a script) starts with SIGINT ignored: atomic_output must not
    turn it back on, and SIGTERM still cleans up."""
    script = textwrap.dedent(f"""
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        from marinesnow.outputs import atomic_output
        with atomic_output({str(tmp_path / "out.bin")!r}) as tmp:
            tmp.write_bytes(b"partial")
            print(tmp, flush=True)
            time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tmp = p.stdout.readline().strip()
    p.send_signal(signal.SIGINT)
    with pytest.raises(subprocess.TimeoutExpired):
        p.wait(timeout=1.5)
    assert os.path.exists(tmp)
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=30)
    assert p.returncode != 0
    assert sorted(os.listdir(tmp_path)) == []


def test_temporary_path_keeps_folder_and_suffix(tmp_path):
    tmp = temporary_path(tmp_path / "a.b.mkv")
    assert tmp.parent == tmp_path and tmp.name == f".a.b.tmp{os.getpid()}.mkv"


def _live_ids() -> set[int]:
    """The IDs of the live processes and of all their threads."""
    ids = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            ids.add(int(d))
            try:
                ids.update(int(t) for t in os.listdir(f"/proc/{d}/task"))
            except OSError:  # ended meanwhile
                pass
    return ids
