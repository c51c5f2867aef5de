"""The command line: outputs, exit codes and one-line errors (through click's CliRunner)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from slipcli.cli import cli


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture
def paper_log(tmp_path):
    path = tmp_path / "paper.csv"
    shutil.copy(SAMPLE_LOGS / "paper.csv", path)
    return path


def _one_line_error(result, code, pattern):
    assert result.exit_code == code, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.output
    assert "Traceback" not in result.output
    import re

    assert re.search(pattern, lines[0]), lines[0]


def test_estimate_writes_all_outputs(paper_log):
    result = run("estimate", paper_log)
    assert result.exit_code == 0, result.output
    out = paper_log.parent / "paper.slipcli"
    assert sorted(p.name for p in out.iterdir()) == [
        ".slipcli-output",
        "overview.png",
        "report.json",
        "report.md",
        "trajectory.csv",
    ]
    traj = pd.read_csv(out / "trajectory.csv")
    for col in ("t", "x", "v", "slip_l", "slip_r", "fdr", "x_wo", "v_wo", "gt_x", "err_x"):
        assert col in traj.columns
    report = json.loads((out / "report.json").read_text())
    assert report["method"] == "B"  # the log has VO
    pos = report["position"]
    assert pos["tracks"]["estimate"]["rmse_m"] < pos["tracks"]["wheel_odometry"]["rmse_m"]
    assert "Position error vs truth [m]  (truth)" in result.output
    assert "wheel_odometry" in result.output and "vo_reset" in result.output
    assert "best baseline that uses no more information than B" in result.output
    assert (out / "overview.png").read_bytes()[:4] == b"\x89PNG"
    assert "## Position error vs truth" in (out / "report.md").read_text()


def test_estimate_json_and_method_a_with_fdr(paper_log, tmp_path):
    result = run(
        "estimate", paper_log, "--method", "A", "--fdr", "14", "--json", "--out", tmp_path / "a"
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["method"] == "A" and report["fdr"]["final_n"] == 14.0
    # Fig. 8: the error accumulates (2 m without the traction bound V_hat <= V_w, 0.24 m with)
    assert report["position"]["tracks"]["estimate"]["final_error_m"] > 0.2
    # plausible (RMSE 0.14 m against wheel odometry's 0.16 m): no health finding
    assert report["health"]["ok"] and "Warning" not in result.stderr


def test_estimate_without_truth_reports_vo_intervals(tmp_path):
    frame = pd.read_csv(SAMPLE_LOGS / "paper.csv").drop(
        columns=["gt_x", "gt_v", "gt_slip_l", "gt_slip_r", "gt_fdr"]
    )
    frame.to_csv(tmp_path / "notruth.csv", index=False)
    result = run("estimate", tmp_path / "notruth.csv", "--json")
    report = json.loads(result.output)
    assert report["reference"] == "vo_intervals" and "position" not in report
    assert report["vo_intervals"]["count"] > 5


def test_existing_output_needs_force(paper_log):
    assert run("estimate", paper_log).exit_code == 0
    _one_line_error(run("estimate", paper_log), 2, r"already exists; use --force")
    assert run("estimate", paper_log, "--force").exit_code == 0


def test_unwritable_output_location(paper_log, tmp_path):
    (tmp_path / "file").write_text("")
    _one_line_error(
        run("estimate", paper_log, "--out", tmp_path / "file" / "dir"), 2, r"file is not a folder"
    )


def test_failure_mid_way_leaves_nothing(paper_log, monkeypatch):
    import slipcli.pipeline.estimate as pipeline

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "overview_figure", boom)
    result = run("estimate", paper_log)
    assert result.exit_code == 130
    assert "interrupted" in result.output
    assert sorted(p.name for p in paper_log.parent.iterdir()) == ["paper.csv"]


def test_internal_error_is_one_line_unless_debug(paper_log, monkeypatch):
    import slipcli.pipeline.estimate as pipeline

    monkeypatch.setattr(pipeline, "compute_metrics", lambda *a: 1 / 0)
    _one_line_error(run("estimate", paper_log), 1, r"internal error: ZeroDivisionError")
    result = run("--debug", "estimate", paper_log, "--force")
    assert isinstance(result.exception, ZeroDivisionError)


@pytest.mark.parametrize(
    ("args", "code", "pattern"),
    [
        (["estimate", "missing.csv"], 2, r"missing.csv: no such file"),
        (["estimate", "."], 1, r"is a directory"),
        (["estimate", "log.txt"], 1, r"unknown log type"),
        (
            ["estimate", "{log}", "--robot", "bad.yaml"],
            2,
            r"bad.yaml:2: robot.mass_kg: must be > 0",
        ),
        (["estimate", "{log}", "--fdr", "-1"], 2, r"--fdr must be >= 0 N"),
        (["estimate", "{novo}", "--method", "B"], 2, r"method B needs VO poses"),
        (
            ["simulate", "x.txt"],
            2,
            r"unknown log type; use one of .csv, .csv.gz, .parquet, .pq, .mcap",
        ),
        (["simulate", "x.csv", "--vo-dropout", "1.5"], 2, r"--vo-dropout must be in \[0, 1\)"),
        (["robot", "check", "bad.yaml"], 2, r"must be > 0, got 0"),
    ],
)
def test_bad_input_one_line_errors(tmp_path, paper_log, monkeypatch, args, code, pattern):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "log.txt").write_text("t\n0\n")
    (tmp_path / "bad.yaml").write_text("robot:\n  mass_kg: 0\n")
    frame = pd.read_csv(paper_log)
    frame.drop(columns=["vo_x", "vo_y", "vo_yaw"]).to_csv(tmp_path / "novo.csv", index=False)
    args = [a.format(log=paper_log, novo=tmp_path / "novo.csv") for a in args]
    _one_line_error(run(*args), code, pattern)


def test_usage_error_exit_2():
    result = run("estimate", "x.csv", "--method", "C")
    assert result.exit_code == 2 and "Invalid value for '--method'" in result.output


def test_simulate_is_reproducible(tmp_path):
    for name in ("a.csv", "b.csv"):
        assert run("simulate", tmp_path / name, "--seed", "3").exit_code == 0
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    frame = pd.read_csv(tmp_path / "a.csv")
    assert {"t", "torque_l", "enc_r", "vo_x", "gt_x", "gt_v"} <= set(frame.columns)
    assert np.isfinite(frame["vo_x"]).sum() == 15


def test_robot_show_round_trip(tmp_path):
    result = run("robot", "show")
    assert result.exit_code == 0 and "mass_kg: 30.6" in result.output
    (tmp_path / "mine.yaml").write_text(result.output)
    assert run("robot", "check", tmp_path / "mine.yaml").exit_code == 0
    again = run("robot", "show", "--robot", tmp_path / "mine.yaml")
    assert again.output == result.output


def test_every_command_has_help_with_example():
    for args in (
        ["estimate"],
        ["simulate"],
        ["info"],
        ["batch"],
        ["tune-fdr"],
        ["robot", "show"],
        ["robot", "check"],
    ):
        result = run(*args, "--help")
        assert result.exit_code == 0 and "Example:" in result.output


def test_python_dash_m(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "slipcli", "--version"], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0 and "slipcli" in result.stdout
