"""Messages and small defects of issue 17 item 7, and the estimator-size bound of #16 item 9."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS, simulated

from slipcli.cli import cli
from slipcli.errors import LogFormatError
from slipcli.logs.align import MAX_ESTIMATOR_SAMPLES, align
from slipcli.logs.convert import log_from_columns
from slipcli.robot import Robot


def _robot(**log_keys) -> Robot:
    return dataclasses.replace(Robot(), log=dataclasses.replace(Robot().log, **log_keys))


def _paper_in(scale: float, robot: Robot):
    cols = simulated(scenario="paper")
    cols["t"] = cols["t"] * scale
    return log_from_columns("run.csv", robot, cols)


@pytest.mark.parametrize(
    ("scale", "declared", "suggested", "step"),
    [(1e3, "s", "ms", "1"), (1e6, "s", "us", "1"), (1e9, "s", "ns", "1"), (1e6, "ms", "us", "1")],
)
def test_time_in_another_unit_suggests_time_unit(scale, declared, suggested, step):
    robot = _robot(time_unit=declared)
    with pytest.raises(
        LogFormatError,
        match=rf"run.csv: sample rate .* Hz is too low .*; the time column looks like {suggested}"
        rf" \(median step {step} ms\): set log.time_unit: {suggested} in the robot file"
        rf" \(now {declared}\)$",
    ):
        align(_paper_in(scale, robot), robot)


def test_time_unit_hint_with_auto_and_fixed_filter_tau():
    """auto tau (the default) would follow a ms log read as s to 1 Hz: refused with the hint;
    a fixed tau refuses it as too slow for that tau, with the hint too."""
    auto = Robot()
    assert auto.estimator.filter_tau_s == "auto"
    with pytest.raises(
        LogFormatError,
        match=r"^run.csv: sample rate 1 Hz is too low for the observer \(below 2 Hz no"
        r" filter_tau_s is picked automatically: .*\); the time column looks like ms \(median"
        r" step 1 ms\): set log.time_unit: ms in the robot file \(now s\)$",
    ):
        align(_paper_in(1e3, auto), auto)
    fixed = dataclasses.replace(
        auto, estimator=dataclasses.replace(auto.estimator, filter_tau_s=0.01)
    )
    with pytest.raises(
        LogFormatError,
        match=r"too low for the observer filter tau = 10 ms .*; the time column looks like ms",
    ):
        align(_paper_in(1e3, fixed), fixed)
    really_slow = dataclasses.replace(
        auto, estimator=dataclasses.replace(auto.estimator, filter_tau_s=3.0)
    )
    assert align(_paper_in(1e3, really_slow), really_slow).dt_s == pytest.approx(0.3)


def test_a_bag_gets_no_time_unit_hint():
    cols = simulated(scenario="paper")
    cols["t"] = cols["t"] * 1e3
    with pytest.raises(LogFormatError, match=r"run.mcap: sample rate 1 Hz is too low") as info:
        align(log_from_columns("run.mcap", Robot(), cols), Robot())
    assert "time_unit" not in str(info.value)


def test_a_slow_log_in_the_right_unit_gets_no_unit_hint():
    cols = simulated(scenario="paper")
    slow = {k: v[::20] for k, v in cols.items()}  # 50 Hz, in seconds as declared
    robot = dataclasses.replace(
        Robot(), estimator=dataclasses.replace(Robot().estimator, filter_tau_s=0.01)
    )
    with pytest.raises(LogFormatError, match=r"sample rate 50 Hz is too low") as info:
        align(log_from_columns("run.csv", robot, slow), robot)
    assert "time_unit" not in str(info.value)


def test_estimator_steps_are_bounded_naming_the_key():
    robot = dataclasses.replace(
        Robot(), estimator=dataclasses.replace(Robot().estimator, sample_time_s=1e-5)
    )
    n = 101_001  # 101 s at 1 kHz: 1.01e7 steps of 10 us
    cols = {"t": np.arange(n) * 1e-3, "torque_l": np.zeros(n), "torque_r": np.zeros(n)}
    cols.update(enc_l=np.zeros(n), enc_r=np.zeros(n))
    with pytest.raises(
        LogFormatError,
        match=r"run.csv: log spans 101 s, 1.01e\+07 estimator steps at estimator.sample_time_s"
        r" = 1e-05 s; at most 1e\+07 fit in memory \(raise estimator.sample_time_s, or split",
    ):
        align(log_from_columns("run.csv", robot, cols), robot)
    assert MAX_ESTIMATOR_SAMPLES == 10_000_000
    fine = {k: v[:100_001] for k, v in cols.items()}  # exactly 1e7 steps
    assert align(log_from_columns("run.csv", robot, fine), robot).time_s.size == 10_000_001


def test_missing_log_is_a_usage_error(tmp_path):
    result = CliRunner().invoke(cli, ["estimate", str(tmp_path / "missing.csv")])
    assert result.exit_code == 2
    assert result.output == f"Error: {tmp_path / 'missing.csv'}: no such file\n"


def test_method_a_summary_has_no_vo_update_line(tmp_path):
    log = tmp_path / "paper.csv"
    shutil.copy(SAMPLE_LOGS / "paper.csv", log)
    a = CliRunner().invoke(
        cli, ["estimate", str(log), "--method", "A", "--out", str(tmp_path / "a")]
    )
    assert a.exit_code == 0, a.output
    assert "VO updates" not in a.output and "n/a N" not in a.output
    assert "  F_dr_hat: initial 16 N, final 16 N" in a.output.splitlines()
    b = CliRunner().invoke(
        cli, ["estimate", str(log), "--method", "B", "--out", str(tmp_path / "b")]
    )
    assert "VO updates corrected F_dr" in b.output


def test_batch_summary_names_each_runs_robot_file(tmp_path):
    root = tmp_path / "runs"
    (root / "sub").mkdir(parents=True)
    shutil.copy(SAMPLE_LOGS / "paper.csv", root / "a.csv")
    shutil.copy(SAMPLE_LOGS / "paper.csv", root / "sub" / "b.csv")
    (root / "sub" / "robot.yaml").write_text("robot:\n  driving_resistance_n: 15\n")
    given = tmp_path / "given.yaml"
    given.write_text("robot:\n  driving_resistance_n: 16\n")
    out = tmp_path / "out"
    result = CliRunner().invoke(
        cli, ["batch", str(root), "--robot", str(given), "--out", str(out), "--jobs", "1"]
    )
    assert result.exit_code == 0, result.output
    summary = pd.read_csv(out / "summary.csv")
    runs = summary[summary["run"].isin(["a.csv", "sub/b.csv"])].set_index("run")["robot_file"]
    assert runs.to_dict() == {"a.csv": str(given), "sub/b.csv": str(root / "sub" / "robot.yaml")}
    (root / "sub" / "robot.yaml").unlink()
    bare = CliRunner().invoke(cli, ["batch", str(root / "sub"), "--out", str(tmp_path / "o3")])
    assert bare.exit_code == 0, bare.output
    assert pd.read_csv(tmp_path / "o3" / "summary.csv")["robot_file"][0] == "<built-in>"


def test_time_in_ms_end_to_end(tmp_path):
    frame = pd.read_csv(SAMPLE_LOGS / "paper.csv")
    frame["t"] = (frame["t"] * 1000).round(3)
    frame.to_csv(tmp_path / "ms.csv", index=False)
    result = CliRunner().invoke(cli, ["estimate", str(tmp_path / "ms.csv")])
    assert result.exit_code == 1
    assert result.output.endswith("set log.time_unit: ms in the robot file (now s)\n")
    assert len(result.output.splitlines()) == 1 and not (tmp_path / "ms.slipcli").exists()
    (tmp_path / "ms.yaml").write_text("log:\n  time_unit: ms\n")
    fixed = CliRunner().invoke(
        cli, ["estimate", str(tmp_path / "ms.csv"), "--robot", str(tmp_path / "ms.yaml")]
    )
    assert fixed.exit_code == 0, fixed.output


def test_terminal_escapes_in_a_log_name_are_shown_escaped(tmp_path):
    """A file name carrying an escape sequence must not reach the terminal raw."""
    from click.testing import CliRunner

    from slipcli.cli import cli

    name = tmp_path / "run\x1b[2Jclear.csv"
    result = CliRunner().invoke(cli, ["estimate", str(name)])
    assert result.exit_code == 2
    assert "\x1b" not in result.output and "run\\x1b[2Jclear.csv: no such file" in result.output
