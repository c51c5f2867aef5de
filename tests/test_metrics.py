"""Metrics on hand-made inputs whose answers are worked out by hand (evo's habit), and the
report's comparison of every track on one reference."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from slipcli.cli import cli
from slipcli.data import VoTrack
from slipcli.evaluation.metrics import (
    FAIR_BASELINES,
    _compare,
    error_stats,
    holdout_errors,
    position_stats,
    split_vo,
)


def test_error_stats_by_hand():
    stats = error_stats(np.array([3.0, -4.0]))
    assert stats["rmse_m"] == pytest.approx(np.sqrt(12.5), abs=1e-15)
    assert (stats["mean_m"], stats["median_m"], stats["std_m"]) == (3.5, 3.5, 0.5)
    assert (stats["min_m"], stats["max_m"]) == (3.0, 4.0)


def test_position_stats_final_and_drift():
    stats = position_stats(np.array([0.0, 0.1, -0.2]), distance_m=4.0)
    assert stats["final_error_m"] == -0.2  # signed
    assert stats["drift_pct"] == pytest.approx(5.0, abs=1e-12)  # |final| per distance
    assert np.isnan(position_stats(np.array([0.1]), 0.0)["drift_pct"])


def test_split_vo_withholds_every_kth_but_never_the_first():
    t = np.arange(10.0)
    vo = VoTrack(t, t * 2, np.zeros(10), np.zeros(10))
    fused, held = split_vo(vo, 3)
    assert held.time_s.tolist() == [2.0, 5.0, 8.0]
    assert fused.time_s.tolist() == [0.0, 1.0, 3.0, 4.0, 6.0, 7.0, 9.0]
    assert split_vo(vo, None) == (vo, None)


def test_holdout_errors_anchor_at_first_fused_pose():
    t = np.linspace(0.0, 10.0, 1001)
    # VO drives along a line at 30 degrees: along-track distance is 0.2 m/s * t
    yaw = np.deg2rad(30.0)
    vt = np.arange(0.0, 10.5, 1.0)
    vo = VoTrack(vt, 5 + 0.2 * vt * np.cos(yaw), -1 + 0.2 * vt * np.sin(yaw), np.full(vt.size, yaw))
    fused, held = split_vo(vo, 2)
    # a track equal to VO up to a constant offset has no error
    assert np.allclose(holdout_errors(0.2 * t + 7.0, t, fused, held), 0.0, atol=1e-12)
    # a track drifting by 0.01 m/s from the first fused pose on: error 0.01 (t - t0)
    drifting = 0.21 * t
    assert np.allclose(holdout_errors(drifting, t, fused, held), 0.01 * held.time_s, atol=1e-12)


def test_improvement_uses_only_fair_baselines():
    def block(**rmse):
        return {k: {"rmse_m": v} for k, v in rmse.items()}

    stats = block(estimate=0.02, wheel_odometry=0.2, vo_reset=0.01, wheel_kf=0.015, wheel_rts=0.005)
    assert FAIR_BASELINES["A"] == ("wheel_odometry",)
    a = _compare(stats, "A")
    assert (a["best_baseline"], a["improvement"]) == ("wheel_odometry", pytest.approx(10.0))
    b = _compare(stats, "B")  # VO-fused: never against VO-less wheel odometry alone
    assert (b["best_baseline"], b["improvement"]) == ("vo_reset", pytest.approx(0.5))
    s = _compare(stats, "smoothed")  # offline: the offline baseline counts too
    assert (s["best_baseline"], s["improvement"]) == ("wheel_rts", pytest.approx(0.25))


def _estimate(*args):
    return CliRunner().invoke(cli, ["estimate", *map(str, args)])


def test_holdout_vo_scores_every_track_on_withheld_poses(tmp_path):
    frame = pd.read_csv(SAMPLE_LOGS / "paper.csv")
    frame.drop(columns=["gt_x", "gt_v", "gt_slip_l", "gt_slip_r", "gt_fdr"]).to_csv(
        tmp_path / "run.csv", index=False
    )
    result = _estimate(tmp_path / "run.csv", "--holdout-vo", "3", "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    block = report["holdout"]
    n_vo = int(frame["vo_x"].notna().sum())
    assert report["reference"] == "vo_holdout"
    assert block["every"] == 3 and block["poses_withheld"] == len(range(2, n_vo, 3))
    assert block["poses_fused"] + block["poses_withheld"] == n_vo
    every = {"estimate", "wheel_odometry", "vo_reset", "wheel_kf", "wheel_rts"}
    assert set(block["tracks"]) == every and set(block["fair_baselines"]) < every
    assert block["best_baseline"] in block["fair_baselines"]
    # the withheld poses never reach the estimator: B made fewer VO updates than poses fused
    assert report["fdr"]["vo_updates"] == block["poses_fused"] - 1


def test_holdout_vo_refusals(tmp_path):
    bad = _estimate(SAMPLE_LOGS / "paper.csv", "--holdout-vo", "1", "--out", tmp_path / "o")
    assert bad.exit_code == 2 and "1 is not in the range x>=2" in bad.output
    frame = pd.read_csv(SAMPLE_LOGS / "paper.csv").drop(columns=["vo_x", "vo_y", "vo_yaw"])
    frame.to_csv(tmp_path / "novo.csv", index=False)
    result = _estimate(tmp_path / "novo.csv", "--holdout-vo", "3", "--method", "A")
    assert result.exit_code == 2
    assert "--holdout-vo needs VO poses and the log has none" in result.output


def test_trajectory_rounded_and_in_readme_order(tmp_path):
    out = tmp_path / "o"
    assert _estimate(SAMPLE_LOGS / "paper.csv", "--out", out).exit_code == 0
    text = (out / "trajectory.csv").read_text().splitlines()
    header = text[0].replace('"', "").split(",")
    assert header[:9] == ["t", "x", "v", "slip_l", "slip_r", "fdr", "x_wo", "v_wo", "moving"]
    decimals = [len(c.split(".")[1]) for line in text[1:2000] for c in line.split(",") if "." in c]
    assert max(decimals) <= 6 and not any("e-" in line for line in text[1:2000])
    parquet = tmp_path / "p"
    assert (
        _estimate(SAMPLE_LOGS / "paper.csv", "--out", parquet, "--format", "parquet").exit_code == 0
    )
    same = pd.read_parquet(parquet / "trajectory.parquet")
    pd.testing.assert_frame_equal(same, pd.read_csv(out / "trajectory.csv"), check_dtype=False)


def test_report_names_version_input_checksum_and_robot_file(tmp_path):
    import hashlib

    from slipcli import __version__

    robot = tmp_path / "r.yaml"
    robot.write_text("robot:\n  driving_resistance_n: 15\n")
    result = _estimate(
        SAMPLE_LOGS / "paper.csv", "--robot", robot, "--out", tmp_path / "o", "--json"
    )
    report = json.loads(result.output)
    assert report["slipcli_version"] == __version__
    data = (SAMPLE_LOGS / "paper.csv").read_bytes()
    assert report["input_sha256"] == hashlib.sha256(data).hexdigest()
    assert report["robot_file"] == str(robot)
    assert report["created_utc"].endswith("+00:00")


def test_batch_gates_on_health_findings_and_report_md_shows_them(tmp_path):
    """A torque constant 8x too high: the health checks find it, batch can gate on it."""
    root = tmp_path / "runs"
    root.mkdir()
    frame = pd.read_csv(SAMPLE_LOGS / "paper.csv")
    frame.to_csv(root / "good.csv", index=False)
    frame[["torque_l", "torque_r"]] *= 8
    frame.to_csv(root / "bad.csv", index=False)
    result = CliRunner().invoke(
        cli, ["batch", str(root), "--out", str(tmp_path / "o"), "--fail-if", "health_findings > 0"]
    )
    assert result.exit_code == 1, result.output
    rows = {r["run"]: r for r in json.loads((tmp_path / "o" / "summary.json").read_text())["runs"]}
    assert rows["good.csv"]["health_findings"] == 0 and rows["good.csv"]["status"] == "ok"
    assert rows["bad.csv"]["health_findings"] > 0 and rows["bad.csv"]["status"] == "fail"
    assert "health_findings > 0" in rows["bad.csv"]["message"]
    md = (tmp_path / "o" / "bad" / "report.md").read_text()
    assert "## Health" in md and "**findings: " in md and "## Time base" in md


def test_holdout_on_a_turning_run_agrees_with_truth(tmp_path):
    """Withheld poses are scored along the path as the methods see VO: on a figure 8, the
    first pose's direction (the old scoring) gave every track about 6 m of 'error'."""
    log = tmp_path / "f8.csv"
    assert CliRunner().invoke(cli, ["simulate", str(log), "--scenario", "figure8"]).exit_code == 0
    result = _estimate(log, "--holdout-vo", "3", "--out", tmp_path / "o", "--json")
    report = json.loads(result.output)
    for name, stats in report["holdout"]["tracks"].items():
        truth_rmse = report["position"]["tracks"][name]["rmse_m"]
        if name != "wheel_odometry":
            assert stats["rmse_m"] < 0.05
        assert stats["rmse_m"] == pytest.approx(truth_rmse, rel=0.6, abs=0.01)
