"""Overlay boxes (``enhance.keep``, ``--keep``): every method's output is its input inside them,
and its own result everywhere else; bad boxes give one line naming the key."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from marinesnow import config as msconfig
from marinesnow.clips import video
from marinesnow.enhance import keep as ek
from marinesnow.enhance import method as em
from marinesnow.enhance import registry
from marinesnow.enhance import sequence as enhance
from marinesnow.errors import UserError

rng = np.random.default_rng(3)
BOXES = [[0, 0, 17, 5], [30, 22, 12, 8]]  # two corners of a 42x30 frame, as a timestamp and a depth readout


def _inside(h, w, boxes):
    """The obvious per-pixel reference of the boxes' union."""
    m = np.zeros((h, w), bool)
    for y in range(h):
        for x in range(w):
            m[y, x] = any(bx <= x < bx + bw and by <= y < by + bh for bx, by, bw, bh in boxes)
    return m


def test_paste_equals_the_pixel_loop_reference():
    for _ in range(20):
        h, w = rng.integers(5, 40, 2)
        boxes = []
        for _ in range(rng.integers(0, 4)):  # overlapping ones too
            x, y = rng.integers(0, w), rng.integers(0, h)
            boxes.append((int(x), int(y), int(rng.integers(1, w - x + 1)), int(rng.integers(1, h - y + 1))))
        result, frame = rng.integers(0, 256, (2, h, w, 3), dtype=np.uint8)
        kept = ek.paste(result, frame, boxes)
        inside = _inside(h, w, boxes)
        assert np.array_equal(kept[inside], frame[inside]) and np.array_equal(kept[~inside], result[~inside])
        assert kept is result if not boxes else not np.shares_memory(kept, result)


@pytest.mark.parametrize("name,spec", [("median_spatial", {"k": 5}), ("median_temporal", {"k": 3, "frames": 5})])
def test_a_method_keeps_the_boxes_and_changes_the_rest_as_before(clip, tmp_path, name, spec):
    src = video.read_video(clip)
    plain = tmp_path / "plain.mkv"
    kept = tmp_path / "kept.mkv"
    enhance.enhance_sequence(name, spec, clip, plain, tmp_path / "plain.json", stills=0, progress=False)
    stats = enhance.enhance_sequence(name, spec, clip, kept, tmp_path / "kept.json", stills=0, progress=False,
                                     keep=BOXES)
    a, b = video.read_video(plain), video.read_video(kept)
    inside = _inside(30, 42, BOXES)
    assert np.array_equal(b[:, inside], src[:, inside])  # the overlay, bit for bit
    assert np.array_equal(b[:, ~inside], a[:, ~inside])  # the rest, exactly what the method gives
    assert not np.array_equal(a[:, inside], src[:, inside])  # so the boxes did something
    assert stats["keep"] == BOXES and json.loads((tmp_path / "kept.json").read_text())["keep"] == BOXES


def test_an_indexed_method_still_gets_its_indices():
    seen = []

    def fn(window, indices=None):
        seen.append(indices)
        return np.full(window.shape[1:], 7, np.uint8)

    m = ek.keeping(em.Method("x", 3, fn, indexed=True), [(1, 1, 2, 2)])
    win = rng.integers(0, 256, (3, 4, 5, 3), dtype=np.uint8)
    out = m(win, [4, 5, 6])
    assert seen == [[4, 5, 6]] and m.window == 3
    assert np.array_equal(out[1:3, 1:3], win[1, 1:3, 1:3]) and (out[0] == 7).all()


def test_an_external_command_is_composited_after_it_ran(clip, tmp_path):
    script = tmp_path / "invert.py"
    script.write_text("import sys\nfrom marinesnow.clips.video import read_video, write_video\n"
                      "write_video(sys.argv[2], 255 - read_video(sys.argv[1]), 12.5)\n")
    out = tmp_path / "ext.mkv"
    enhance.enhance_sequence("inv", {"kind": "external", "command": f"{sys.executable} {script} {{input}} {{output}}"},
                             clip, out, tmp_path / "ext.json", stills=0, progress=False, keep=BOXES)
    src, got = video.read_video(clip), video.read_video(out)
    inside = _inside(30, 42, BOXES)
    assert np.array_equal(got[:, inside], src[:, inside])
    assert np.array_equal(got[:, ~inside], 255 - src[:, ~inside])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ext.json", "ext.mkv", "in.mkv", "invert.py"]


@pytest.mark.parametrize("box,problem", [([30, 22, 13, 8], "is outside the 42x30 frame"),
                                         ([0, 0, 0, 5], "has no area")])
def test_a_bad_box_is_one_line_and_nothing_is_written(clip, tmp_path, box, problem):
    with pytest.raises(UserError, match=rf"^eval_sequences\.s\.keep\[1\]: box \[.*\] {problem}"):
        enhance.enhance_sequence("none", {}, clip, tmp_path / "o" / "x.mkv", tmp_path / "o" / "x.json",
                                 stills=0, progress=False, keep=[[0, 0, 1, 1], box],
                                 keep_where="eval_sequences.s.keep")
    assert not (tmp_path / "o").exists() or list((tmp_path / "o").iterdir()) == []


@pytest.mark.parametrize("text", ["1,2,3", "1,2,3,x", "1,-2,3,4", ""])
def test_parse_box_refuses_anything_but_four_pixels(text):
    with pytest.raises(UserError, match=r"--keep .*: expected X,Y,W,H"):
        ek.parse_box(text)
    assert ek.parse_box(" 1, 2,3 ,4") == [1, 2, 3, 4]


def test_the_command_line_keeps_the_boxes(clip, tmp_path):
    out = tmp_path / "cli.mkv"
    cmd = [sys.executable, "-m", "marinesnow.cli", "enhance", str(clip), "--out", str(out), "--method", "median_spatial",
           "--keep", "0,0,17,5", "--keep", "30,22,12,8", "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    src, got = video.read_video(clip), video.read_video(out)
    inside = _inside(30, 42, BOXES)
    assert np.array_equal(got[:, inside], src[:, inside]) and not np.array_equal(got, src)
    r = subprocess.run(cmd[:-5] + ["--keep", "40,0,5,5", "-q"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [
        "marinesnow: error: --keep[0]: box [40, 0, 5, 5] is outside the 42x30 frame"]


def test_a_sequences_own_keep_replaces_the_global_one():
    cfg = {"enhance": {"keep": [[0, 0, 4, 4]]},
           "eval_sequences": {"a": {"recording": "r", "start": 0, "end": 1},
                              "b": {"recording": "r", "start": 0, "end": 1, "keep": []},
                              "c": {"recording": "r", "start": 0, "end": 1, "keep": [[1, 2, 3, 4]]}}}
    assert msconfig.keep_boxes(cfg, "a") == ([[0, 0, 4, 4]], "enhance.keep")
    assert msconfig.keep_boxes(cfg, "b") == ([], "eval_sequences.b.keep")
    assert msconfig.keep_boxes(cfg, "c") == ([[1, 2, 3, 4]], "eval_sequences.c.keep")
    assert msconfig.keep_boxes({}, "a") == ([], "enhance.keep")


def test_the_schema_takes_keep_in_both_places_and_refuses_a_bad_box():
    base = {"recordings": {"r": {"path": "x.mp4"}},
            "eval_sequences": {"s": {"recording": "r", "start": 0, "end": 1, "keep": [[0, 0, 4, 4]]}},
            "enhance": {"keep": [[1, 1, 2, 2]]}}
    filled = msconfig.fill_defaults(json.loads(json.dumps(base)))
    assert filled["enhance"]["keep"] == [[1, 1, 2, 2]]
    del base["enhance"]
    assert msconfig.fill_defaults(base)["enhance"]["keep"] == []
    bad = json.loads(json.dumps(base))
    bad["eval_sequences"]["s"]["keep"] = [[0, 0, 4]]
    with pytest.raises(UserError, match=r"key 'eval_sequences\.s\.keep\.0'"):
        msconfig.fill_defaults(bad)


def test_the_plan_check_names_a_box_outside_the_recording(clip):
    cfg = {"recordings": {"r": {"path": str(clip)}},
           "eval_sequences": {"s": {"recording": "r", "start": 0, "end": 0.5}},
           "enhance": {"keep": [[0, 0, 42, 30]]}}
    msconfig.check_plan(cfg)
    cfg["enhance"]["keep"].append([10, 10, 40, 5])
    with pytest.raises(UserError, match=r"key 'enhance\.keep\.1': box \[10, 10, 40, 5\] is outside the 42x30 frame"):
        msconfig.check_plan(cfg)
    cfg["eval_sequences"]["s"]["keep"] = [[0, 0, 0, 3]]
    with pytest.raises(UserError, match=r"key 'eval_sequences\.s\.keep\.0': box \[0, 0, 0, 3\] has no area"):
        msconfig.check_plan(cfg)


def test_registry_methods_are_untouched_without_boxes():
    m = registry.make_method("none", {})
    assert ek.keeping(m, []) is m
