"""What a user gets from bad input: exit status 2, one line on stderr naming the file, key or
setting, and nothing written (issue 15). Each case runs the real CLI in-process."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import make_h264

from marinesnow.cli import main


@pytest.fixture(scope="module")
def rec(tmp_path_factory) -> Path:
    return make_h264(tmp_path_factory.mktemp("bad") / "x.mp4", 30, gop_s=1.0)


def fails(capsys, argv, *names) -> str:
    """Run ``marinesnow argv``; expect exit status 2 and one stderr line naming every ``names``."""
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for n in names:
        assert str(n) in err, err
    return err


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_out_equal_to_the_input_is_refused_before_anything_is_written(rec, tmp_path, capsys):
    before = rec.read_bytes()
    link = tmp_path / "link.mp4"
    link.symlink_to(rec)
    fails(capsys, ["extract", rec, "--start", 1, "--end", 2, "--out", rec, "-q"], rec, "is the input")
    fails(capsys, ["extract", rec, "--start", 1, "--end", 2, "--out", link, "-q"], link, "is the input")
    fails(capsys, ["enhance", rec, "--method", "none", "--out", rec, "-q"], rec, "is the input")
    fails(capsys, ["extract", rec, "--start", 1, "--end", 2, "--out", tmp_path / "c.mkv", "--preview",
                   tmp_path / "c.mkv", "-q"], "c.mkv", "is also the output")
    fails(capsys, ["enhance", rec, "--method", "none", "--out", tmp_path / "e.mkv", "--preview",
                   tmp_path / "e.mkv", "-q"], "e.mkv", "is also the output")
    fails(capsys, ["evaluate", rec, "--out", rec], rec, "is the input")
    assert rec.read_bytes() == before
    assert listing(tmp_path) == ["link.mp4"]


SETTINGS = [("median_spatial", "k=-1", "--set k"), ("median_spatial", "k=abc", "--set k"),
            ("median_spatial", "k=4", "--set k"), ("median_spatial", "kk=5", "kk"),
            ("median_temporal", "frames=0", "--set frames"), ("median_temporal", "frames=-3", "--set frames"),
            ("median_adaptive", "max_k=1", "--set max_k"), ("model", "tile=0", "--set tile"),
            ("model", "overlap=448", "--set overlap")]


@pytest.mark.parametrize("method,setting,named", SETTINGS)
def test_a_bad_method_setting_is_one_line_naming_it(rec, tmp_path, capsys, method, setting, named):
    extra = ["--checkpoint", tmp_path / "m.pt"] if method == "model" else []
    fails(capsys, ["enhance", rec, "--method", method, "--set", setting, *extra, "--out", tmp_path / "e.mkv", "-q"],
          named)
    assert listing(tmp_path) == []


def test_model_without_checkpoint_and_a_random_checkpoint(rec, tmp_path, capsys):
    # without --checkpoint the shipped weights run (issue 14; a missing or corrupt weights file is
    # one line too: tests/models/test_weights.py); a file that is no model is one line
    junk = tmp_path / "r.pt"
    junk.write_bytes(np.random.default_rng(0).bytes(5000))
    fails(capsys, ["enhance", rec, "--method", "model", "--checkpoint", junk, "--out", tmp_path / "e.mkv", "-q"],
          junk, "not a readable model file")
    assert listing(tmp_path) == ["r.pt"]


def test_unwritable_output_is_one_line(rec, tmp_path, capsys):
    target = Path("/sys/marinesnow-test.mkv")  # read-only even for root
    try:
        target.touch()
        target.unlink()
        pytest.skip("/sys is writable here")
    except OSError:
        pass
    fails(capsys, ["extract", rec, "--start", 1, "--end", 2, "--out", target, "-q"], target, "cannot be written")
    fails(capsys, ["enhance", rec, "--method", "none", "--out", target, "-q"], target)
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    fails(capsys, ["extract", rec, "--start", 1, "--end", 2, "--out", blocker / "c.mkv", "-q"], blocker)


def test_more_bad_values(rec, tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    fails(capsys, ["extract", frames, "--fps", "nan", "--start", 0, "--end", 1, "--out", tmp_path / "f.mkv", "-q"],
          frames, "fps")
    fails(capsys, ["extract", rec, "--start=-1", "--end", 2, "--out", tmp_path / "c.mkv", "-q"], "--start",
          "negative")
    intr = tmp_path / "intrinsics.json"
    intr.write_text(json.dumps({"fx": 50, "fy": 50, "cx": 32, "cy": 24, "width": 0, "height": 48}))
    fails(capsys, ["evaluate", rec, "--intrinsics", intr, "--out", tmp_path / "m"], intr, "width")
    poses = tmp_path / "poses.txt"
    poses.write_text("0 0 0 0 0 0 0 1\n0.1 nan 0 0 0 0 0 1\n")
    fails(capsys, ["evaluate", rec, "--poses", poses, "--out", tmp_path / "m"], poses, "NaN")
    assert not (tmp_path / "m" / "metrics.json").exists() and not (tmp_path / "f.mkv").exists()


def test_external_command_expands_only_input_and_output(rec, tmp_path, capsys):
    out = tmp_path / "e.mkv"
    main(["enhance", str(rec), "--method", "external", "--out", str(out), "-q",
          "--command", "cp {input} {output} && test -n \"${PWD}\" && echo '{x}' >/dev/null"])
    assert out.exists() and listing(tmp_path) == ["e.json", "e.mkv"]


def test_clean_twin_of_another_size_or_length_is_refused(rec, tmp_path, capsys):
    small = make_h264(tmp_path / "small.mp4", 30, gop_s=1.0, h=32, w=48)
    short = make_h264(tmp_path / "short.mp4", 5, gop_s=1.0)
    fails(capsys, ["evaluate", rec, "--clean", small, "--out", tmp_path / "m"], small, "48x32")
    fails(capsys, ["evaluate", rec, "--clean", short, "--out", tmp_path / "m"], short, "5 of the video's 30")
    assert not (tmp_path / "m" / "metrics.json").exists()


def test_ffmpeg_says_nothing_of_its_own(rec, tmp_path):
    """A subprocess: under pytest, logging has handlers, and FFmpeg's lines would not reach stderr."""
    import subprocess
    import sys

    trunc = tmp_path / "trunc.mp4"
    trunc.write_bytes(rec.read_bytes()[:3000])  # no moov atom: FFmpeg logs "moov atom not found"
    r = subprocess.run([sys.executable, "-m", "marinesnow.cli", "extract", str(trunc), "--start", "0", "--end", "1",
                        "--out", str(tmp_path / "c.mkv"), "-q"], capture_output=True, text=True)
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1 and str(trunc) in err, err


def test_yaml_duplicate_key_and_syntax_error_name_file_and_line(rec, tmp_path, capsys):
    dup = tmp_path / "dup.yaml"
    dup.write_text("metrics:\n  threads: 1\nmetrics:\n  threads: 2\n")
    fails(capsys, ["evaluate", rec, "--config", dup, "--out", tmp_path / "m"], f"{dup}:3", "duplicate key")
    bad = tmp_path / "bad.yaml"
    bad.write_text("metrics:\n  threads: [1\n")
    fails(capsys, ["evaluate", rec, "--config", bad, "--out", tmp_path / "m"], f"{bad}:")
