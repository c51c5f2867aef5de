"""slipcli tune-fdr: recovers a known F_dr (and a + b|V|), with an interval; refuses what
cannot be fitted; --write keeps the user's robot file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import simulated

from slipcli.cli import cli
from slipcli.errors import LogFormatError
from slipcli.pipeline import run_tune
from slipcli.report.files import write_table


def _log(tmp_path, name, **kwargs):
    cols = simulated(**kwargs)
    write_table(cols, tmp_path / name)
    return tmp_path / name, cols


def _moving_mean_fdr(cols):
    moving = np.abs(cols["gt_v"]) > 0.01
    return float(np.mean(cols["gt_fdr"][moving]))


@pytest.fixture(scope="module")
def three_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tune")
    return [_log(tmp, f"run{s}.csv", scenario="long", seed=s, duration_s=60.0) for s in (1, 2, 3)]


def test_one_run_recovers_fdr_within_2_percent_and_interval_covers(three_runs, tmp_path):
    path, cols = three_runs[0]
    result = run_tune([path], out_dir=tmp_path / "t")
    fit = result.report["fit"]["fdr_n"]
    truth = _moving_mean_fdr(cols)
    assert abs(fit["value"] - truth) < 0.02 * truth
    assert fit["low_95"] <= truth <= fit["high_95"]
    run_ = result.report["runs"][0]
    assert run_["rmse_after_m"] <= run_["rmse_before_m"]
    assert abs(run_["estimation_b_mean_fdr_n"] - truth) < 0.02 * truth  # the cross-check
    assert (tmp_path / "t" / "tune.png").read_bytes()[:4] == b"\x89PNG"


def test_several_runs_are_tighter(three_runs, tmp_path):
    one = run_tune([three_runs[0][0]], out_dir=tmp_path / "one").report["fit"]["fdr_n"]
    all_ = run_tune([p for p, _ in three_runs], out_dir=tmp_path / "all").report
    fit = all_["fit"]["fdr_n"]
    truth = np.mean([_moving_mean_fdr(c) for _, c in three_runs])
    assert fit["high_95"] - fit["low_95"] < one["high_95"] - one["low_95"]
    assert fit["low_95"] <= truth <= fit["high_95"]
    assert len(all_["runs"]) == 3 and all("fdr_n" in r["fit"] for r in all_["runs"])


def test_linear_model_recovers_both_coefficients(tmp_path):
    logs = [
        _log(
            tmp_path,
            f"lin{s}.csv",
            scenario="long",
            seed=s,
            duration_s=60.0,
            fdr_n=12.0,
            fdr_speed_coeff_ns_per_m=20.0,
            fdr_amplitude_n=0.0,
        )[0]
        for s in (1, 2)
    ]
    report = run_tune(logs, model="linear", out_dir=tmp_path / "t").report
    assert abs(report["fit"]["fdr_n"]["value"] - 12.0) < 0.02 * 12.0
    assert abs(report["fit"]["speed_coeff_ns_per_m"]["value"] - 20.0) < 0.05 * 20.0


def test_vo_reference_without_truth(tmp_path):
    cols = simulated(scenario="long", seed=1, duration_s=60.0)
    for key in ("gt_x", "gt_v", "gt_slip_l", "gt_slip_r", "gt_fdr"):
        cols.pop(key)
    write_table(cols, tmp_path / "vo.csv")
    report = run_tune([tmp_path / "vo.csv"], out_dir=tmp_path / "t").report
    assert report["reference"] == "vo"
    assert abs(report["fit"]["fdr_n"]["value"] - 16.0) < 0.03 * 16.0


def test_refuses_without_reference(tmp_path):
    cols = simulated(scenario="paper")
    keep = {k: cols[k] for k in ("t", "torque_l", "torque_r", "enc_l", "enc_r")}
    write_table(keep, tmp_path / "bare.csv")
    with pytest.raises(LogFormatError, match="no reference to fit F_dr against"):
        run_tune([tmp_path / "bare.csv"], out_dir=tmp_path / "t")


def test_refuses_robot_that_never_moved(tmp_path):
    t = np.arange(0, 5, 1e-3)
    zeros = np.zeros_like(t)
    write_table(
        {
            "t": t,
            "torque_l": zeros,
            "torque_r": zeros,
            "enc_l": zeros,
            "enc_r": zeros,
            "gt_x": zeros,
        },
        tmp_path / "parked.csv",
    )
    with pytest.raises(LogFormatError, match="the robot never moved"):
        run_tune([tmp_path / "parked.csv"], out_dir=tmp_path / "t")


def test_refuses_too_little_motion(tmp_path):
    cols = simulated(scenario="paper")
    short = {k: v[1000:1400] for k, v in cols.items()}  # 0.4 s of starting to roll
    short["gt_x"] = short["gt_x"] + np.linspace(0, 0.06, short["t"].size)
    write_table(short, tmp_path / "short.csv")
    with pytest.raises(LogFormatError, match="too little motion to tell F_dr apart"):
        run_tune([tmp_path / "short.csv"], out_dir=tmp_path / "t")


def test_write_keeps_comments_and_cli(three_runs, tmp_path):
    robot = tmp_path / "mine.yaml"
    robot.write_text(
        "# my robot, weighed 2026-12-01\nrobot:\n  mass_kg: 30.6  # with battery\n"
        "  driving_resistance_n: 10  # first guess\n"
    )
    result = CliRunner().invoke(
        cli,
        [
            "tune-fdr",
            str(three_runs[0][0]),
            "--robot",
            str(robot),
            "--write",
            str(tmp_path / "tuned.yaml"),
            "--out",
            str(tmp_path / "t"),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    fitted = json.loads(result.output)["fit"]["fdr_n"]["value"]
    text = (tmp_path / "tuned.yaml").read_text()
    assert "# my robot, weighed 2026-12-01" in text and "# with battery" in text
    assert "# first guess" in text and f"driving_resistance_n: {float(f'{fitted:.6g}')}" in text
    again = CliRunner().invoke(
        cli,
        [
            "tune-fdr",
            str(three_runs[0][0]),
            "--write",
            str(tmp_path / "tuned.yaml"),
            "--out",
            str(tmp_path / "u"),
        ],
    )
    assert again.exit_code == 2 and "already exists" in again.output
