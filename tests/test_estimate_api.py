"""Estimate.to_pandas() and Estimate.plot(ax=...): the estimate in a notebook, without files."""

from __future__ import annotations

import numpy as np
import pandas as pd
from conftest import SAMPLE_LOGS, simulated
from matplotlib.figure import Figure

from slipcli.estimation.run import estimate
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.convert import log_from_columns
from slipcli.pipeline import run_estimate
from slipcli.robot import Robot


def test_to_pandas_is_trajectory_csv_unrounded(tmp_path):
    robot = Robot()
    path = SAMPLE_LOGS / "paper.csv"
    est = estimate(align(open_log(path, robot), robot), robot)
    table = est.to_pandas()
    run_estimate(path, out_dir=tmp_path / "o")
    written = pd.read_csv(tmp_path / "o" / "trajectory.csv")
    assert len(table) == len(written) == est.time_s.size
    for name in ("t", "x", "y", "yaw", "s", "v", "slip_l", "slip_r", "fdr", "x_wo", "v_wo"):
        np.testing.assert_allclose(table[name], written[name], atol=5.1e-7, err_msg=name)
    assert (table["moving"].astype(int) == written["moving"]).all()


def test_to_pandas_of_a_planar_run_has_the_pose():
    robot = Robot()
    aligned = align(log_from_columns("f8.csv", robot, simulated(scenario="figure8", seed=3)), robot)
    est = estimate(aligned, robot)
    table = est.to_pandas()
    np.testing.assert_array_equal(table["y"], est.planar.y_m)
    np.testing.assert_array_equal(table["yaw"], est.planar.yaw_rad)
    np.testing.assert_array_equal(table["s"], est.x_m)
    assert np.ptp(table["y"]) > 1.0


def test_plot_draws_the_estimate_and_wheel_odometry_on_the_given_axes():
    robot = Robot()
    est = estimate(align(open_log(SAMPLE_LOGS / "paper.csv", robot), robot), robot)
    ax = Figure().subplots()
    assert est.plot(ax=ax) is ax
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"estimate (B)", "wheel odometry"}
    np.testing.assert_array_equal(lines["estimate (B)"].get_ydata(), est.x_m)
    np.testing.assert_array_equal(lines["wheel odometry"].get_ydata(), est.x_wo_m)
    own = est.plot()
    assert own is not ax and len(own.get_lines()) == 2
