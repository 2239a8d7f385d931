"""One sequence × method end to end (files in, files out), the options, the summary table, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from marinesnow.errors import UserError
from marinesnow.metrics import evaluate as ev
from marinesnow.metrics import summary, synthetic

REPO = Path(__file__).resolve().parents[2]


def _schema_defaults(node: dict) -> dict:
    out = {}
    for key, sub in node.get("properties", {}).items():
        if sub.get("type") == "object" and "properties" in sub:
            out[key] = _schema_defaults(sub)
        elif "default" in sub:
            out[key] = sub["default"]
    return out


def test_schema_config_and_code_defaults_agree():
    schema = yaml.safe_load((REPO / "workflow/schemas/config.schema.yaml").read_text())
    defaults = _schema_defaults(schema["properties"]["metrics"])
    assert ev.MetricsOptions.from_config(defaults) == ev.MetricsOptions()
    shipped = yaml.safe_load((REPO / "config/config.yaml").read_text())["metrics"]
    assert ev.MetricsOptions.from_config(shipped) == ev.MetricsOptions()


def test_unknown_or_bad_options_name_the_key():
    with pytest.raises(UserError, match=r"metrics.dense': unknown key\(s\) 'voxels'"):
        ev.MetricsOptions.from_config({"dense": {"voxels": 0.1}})
    with pytest.raises(UserError, match="metrics.features.detector"):
        ev.MetricsOptions.from_config({"features": {"detector": "surf"}})
    with pytest.raises(UserError, match=r"key 'metrics': unknown key\(s\) 'frames'"):
        ev.MetricsOptions.from_config({"frames": 3})


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return synthetic.write_recording(tmp_path_factory.mktemp("rec"), 18, 320, 180, fps=10, depth_every=3)


@pytest.fixture(scope="module")
def evaluated(recording, tmp_path_factory):
    out = tmp_path_factory.mktemp("ev")
    opts = ev.MetricsOptions.from_config({"sfm": {"stride": 2}})
    gt = {k: recording[k] for k in ("clean", "poses", "intrinsics", "depth")}
    res = {}
    for method, video in (("none", recording["video"]), ("clean", recording["clean"])):
        res[method] = ev.evaluate(video, out / method / "syn", opts, gt_files=gt, input_video=recording["video"],
                                  labels={"sequence": "syn", "method": method})
    return out, res


def test_the_metrics_move_the_right_way_on_a_rendered_sequence(evaluated):
    _, res = evaluated
    snowy, clean = res["none"]["metrics"], res["clean"]["metrics"]
    assert snowy["keypoints_per_frame"] > 1.05 * clean["keypoints_per_frame"]
    assert snowy["matches_inlier_per_pair"] < clean["matches_inlier_per_pair"]
    assert snowy["dense_points"] < clean["dense_points"]
    assert snowy["psnr"] < 40 and clean["psnr"] is None  # identical to the truth: infinite PSNR
    assert snowy["ssim"] < clean["ssim"] == pytest.approx(1.0)
    # on the (detected) snow the twin has taken all of the snow's light away, the input none
    assert snowy["snow_removed"] == 0.0 and clean["snow_removed"] == 1.0


def test_outputs_and_ground_truth_metrics(evaluated):
    out, res = evaluated
    folder = out / "none" / "syn"
    for name in ("metrics.json", "frames.csv", "trajectory.txt", "dense.ply"):
        assert (folder / name).stat().st_size > 0
    def no_nan(name):
        raise AssertionError(f"metrics.json holds {name}: not JSON")

    m = json.loads((folder / "metrics.json").read_text(), parse_constant=no_nan)["metrics"]
    assert m["sfm_registered_fraction"] == 1.0 and m["ate_unit"] == "m"
    # the mapper's restarts (the default: 3), each run's figures kept, the best one's reported
    assert [r["seed"] for r in m["sfm_runs"]] == [0, 1, 2]
    assert m["sfm_points"] == m["sfm_runs"][m["sfm_run_kept"]]["sfm_points"]
    assert m["ate_rmse"] < 0.005 and m["rpe_rot_rmse_deg"] < 0.5
    assert m["dense_within_depth_tol"] > 0.8 and m["dense_completeness"] > 0.3
    from marinesnow.metrics.trajectory import read_tum

    traj = read_tum(folder / "trajectory.txt", fps=10, unit="sfm")
    assert list(traj.frames) == list(range(0, 18, 2))
    assert m["warp_pairs"] == 6 and m["warp_error"] > 0  # depth every 3rd frame: 0→1, 3→4, …, 15→16


def test_the_clean_twin_is_measured_on_the_sequence_frames_only(recording, tmp_path):
    """The clean twin is a whole recording; as the ceiling of a sequence it is measured on that
    sequence's frames (recording frames 4–13 here), so its totals compare with the method's."""
    opts = ev.MetricsOptions.from_config({"sfm": {"stride": 2}})
    gt = {k: recording[k] for k in ("clean", "poses", "intrinsics", "depth")}
    res = ev.evaluate(recording["clean"], tmp_path / "c", opts, gt_files=gt, first_frame=4, skip=4, count=10,
                      input_video=recording["video"])
    m = res["metrics"]
    assert m["frames"] == 10 and res["sfm_registered_frames"][-1] <= 13
    assert m["psnr"] is None  # frame for frame the truth: the frames line up


def test_summary_table_with_ratios(evaluated, tmp_path):
    out, _ = evaluated
    files = sorted(out.glob("*/syn/metrics.json"))
    df = summary.write_summary(files, tmp_path / "s.csv", tmp_path / "s.json")
    assert list(df["method"]) == ["none", "clean"]  # 'none' first
    assert df.loc[0, "dense_points_vs_none"] == pytest.approx(1.0)
    assert df.loc[1, "dense_points_vs_none"] > 1.0
    back = json.loads((tmp_path / "s.json").read_text())
    assert back["n_rows"] == 2 and "ate_rmse" in back["columns"]
    assert (tmp_path / "s.csv").read_text().startswith("sequence,method,frames,")


def test_cli_evaluate(recording, tmp_path, capsys):
    from marinesnow.cli import main

    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"recordings": {}, "metrics": {"sfm": {"stride": 4}, "max_frames": 12}}))
    assert main(["evaluate", str(recording["clean"]), "--out", str(tmp_path / "o"), "--config", str(cfg),
                 "--poses", str(recording["poses"]), "--intrinsics", str(recording["intrinsics"])]) == 0
    printed = capsys.readouterr().out
    assert '"sfm_registered_fraction": 1.0' in printed
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["metrics"]["frames"] == 12 and m["metrics"]["sfm_images"] == 3
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", str(tmp_path / "missing.mkv"), "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "missing.mkv: does not exist" in capsys.readouterr().err


def test_ground_truth_files_are_validated(tmp_path):
    (tmp_path / "i.json").write_text('{"fx": 1}')
    with pytest.raises(UserError, match="i.json"):
        ev.read_intrinsics(tmp_path / "i.json", 64, 48)
    np.savez(tmp_path / "d.npz", depth=np.ones((2, 4, 4)), frames=np.arange(3))
    with pytest.raises(UserError, match="2 depth maps but 3 frame indices"):
        ev.read_depths(tmp_path / "d.npz")
    (tmp_path / "intr.json").write_text(json.dumps({"fx": 100, "fy": 100, "cx": 63.5, "cy": 47.5,
                                                    "width": 128, "height": 96}))
    K = ev.read_intrinsics(tmp_path / "intr.json", 64, 48)  # half size: pixel centres move too
    np.testing.assert_allclose(K, [[50, 0, 31.5], [0, 50, 23.5], [0, 0, 1]])


def test_report_section_without_a_summary_says_so():
    from marinesnow.report import ReportContext
    from marinesnow.report import metrics as report_metrics

    html = report_metrics.render([], ReportContext(config={}))
    assert "No metrics summary" in html and 'id="metrics"' in html


def test_clean_json_cleans_nested_values():
    from marinesnow.metrics.evaluate import _clean_json

    d = _clean_json({"a": np.float32(1.5), "b": float("nan"), "runs": [{"x": float("inf"), "n": np.int64(3)}, 2]})
    assert d == {"a": 1.5, "b": None, "runs": [{"x": None, "n": 3}, 2]}
    assert isinstance(d["runs"][0]["n"], int)
    json.dumps(d, allow_nan=False)
