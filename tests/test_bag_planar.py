"""Planar truth read as it is (x, y, yaw) from MCAP, its distance along the path (what
tune-fdr's truth reference and the report's along-track errors use), and a simulated planar
run that reads back from MCAP to the estimate its CSV gives."""

from __future__ import annotations

import numpy as np
import pytest
from bagtools import joint_msg
from conftest import aligned_from, simulated

from slipcli.data import Truth
from slipcli.estimation.run import Method, estimate
from slipcli.evaluation.tune import prepare
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.pipeline import SimulateOptions, run_simulate
from slipcli.robot import Robot


@pytest.fixture(scope="module")
def cols():
    return {k: v[:6001] for k, v in simulated(scenario="paper", seed=1).items()}


@pytest.fixture(scope="module")
def planar_logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("planar")
    opts = SimulateOptions(scenario="figure8", seed=3)
    for name in ("sim.mcap", "sim.csv"):
        run_simulate(folder / name, opts)
    robot = Robot()
    return open_log(folder / "sim.mcap", robot), open_log(folder / "sim.csv", robot)


def test_planar_mcap_holds_the_planar_truth_and_gyro(planar_logs):
    mcap, csv = planar_logs
    rows = np.arange(0, csv.time_s.size, 10)  # truth every 10th sample
    np.testing.assert_allclose(mcap.truth.time_s, csv.time_s[rows], atol=1e-9)
    for name in ("x_m", "y_m", "yaw_rad", "v_mps"):
        np.testing.assert_allclose(
            getattr(mcap.truth, name), getattr(csv.truth, name)[rows], rtol=0, atol=1e-12
        )
    assert np.ptp(mcap.truth.y_m) > 1.0  # the figure 8 really leaves the x axis
    np.testing.assert_array_equal(mcap.imu.gyro_z_rad_s, csv.imu.gyro_z_rad_s)
    assert np.isnan(mcap.imu.accel_x_mps2).all()  # the simulator has no accelerometer


@pytest.mark.parametrize("method", [Method.B, Method.SMOOTHED])
def test_planar_mcap_round_trips_to_the_csv_estimate(planar_logs, method):
    mcap, csv = planar_logs
    robot = Robot()
    a = estimate(align(mcap, robot), robot, method)
    b = estimate(align(csv, robot), robot, method)
    for name in ("x_m", "y_m", "yaw_rad"):
        np.testing.assert_allclose(
            getattr(a.planar, name), getattr(b.planar, name), rtol=0, atol=1e-12
        )
    assert np.ptp(b.planar.yaw_rad) > 3.0  # turns, and the gyro took part


def test_planar_truth_scores_as_the_csv_does(planar_logs):
    from slipcli.evaluation.planar import planar_truth

    mcap, csv = planar_logs
    robot = Robot()
    ests = [estimate(align(log, robot), robot, Method.B) for log in (mcap, csv)]
    truths = [planar_truth(e, align(log, robot)) for e, log in zip(ests, planar_logs, strict=True)]
    # compared where the MCAP has truth (every 10th sample; between them it is interpolated)
    rows = np.arange(0, ests[0].time_s.size, 10)
    for name in ("x_m", "y_m", "yaw_rad"):
        np.testing.assert_allclose(truths[0][name][rows], truths[1][name][rows], rtol=0, atol=1e-12)


def test_straight_mcap_truth_is_the_pose_not_a_projection(tmp_path, cols):
    """Odometry truth in a frame turned by 0.5 rad: x, y, yaw are read as they are."""
    from bagtools import msgdef, odom_msg
    from mcap_ros2.writer import Writer

    yaw0 = 0.5
    path = tmp_path / "turned.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState", msgdef("sensor_msgs/msg/JointState"))
        od = w.register_msgdef("nav_msgs/msg/Odometry", msgdef("nav_msgs/msg/Odometry"))
        for k, t in enumerate(cols["t"].tolist()):
            ns = int(round(t * 1e9))
            w.write_message(
                "/joint_states", js, joint_msg(t, cols, k), log_time=ns, publish_time=ns
            )
            x, y = cols["gt_x"][k] * np.cos(yaw0), cols["gt_x"][k] * np.sin(yaw0)
            truth = odom_msg(t, x, y, yaw0)
            w.write_message("/ground_truth/odom", od, truth, log_time=ns, publish_time=ns)
        w.finish()
    truth = open_log(path, Robot()).truth
    np.testing.assert_allclose(truth.x_m, cols["gt_x"] * np.cos(yaw0), atol=1e-12)
    np.testing.assert_allclose(truth.y_m, cols["gt_x"] * np.sin(yaw0), atol=1e-12)
    np.testing.assert_allclose(truth.yaw_rad, yaw0, atol=1e-12)


def test_along_path_of_an_arc_is_its_length():
    """A quarter circle of radius 2 m driven forward, then backed up 0.5 m along it."""
    theta = np.linspace(0.0, np.pi / 2, 2001)
    back = theta[-1] - np.linspace(0.0, 0.25, 501)[1:]  # 0.25 rad back = 0.5 m
    angle = np.concatenate((theta, back))
    x, y = 2.0 * np.sin(angle), 2.0 * (1.0 - np.cos(angle))
    truth = Truth(time_s=np.arange(angle.size) * 0.01, x_m=x, y_m=y, yaw_rad=angle)
    along = truth.along_path_m()
    # each step counts its chord, 2 R sin(d/2) for d rad: R d^3 / 24 short, 1e-7 m in all
    np.testing.assert_allclose(along, 2.0 * (angle - angle[0]), rtol=0, atol=1e-7)
    assert Truth(time_s=truth.time_s, x_m=x).along_path_m() is x  # no y/yaw: x as it is


def test_along_path_holds_over_nan_rows():
    t = np.arange(5.0)
    truth = Truth(t, np.array([0, 1, np.nan, 3, 4.0]), y_m=np.zeros(5), yaw_rad=np.zeros(5))
    np.testing.assert_allclose(truth.along_path_m(), [0, 1, 2, 3, 4])


def test_tune_truth_reference_does_not_depend_on_the_truth_frame(cols):
    """The same straight run with its truth in a frame turned by 0.8 rad: tune-fdr fits
    against the same distances (before, a turned frame's x was fitted as the distance)."""
    robot = Robot()
    plain = dict(cols, gt_y=np.zeros_like(cols["gt_x"]), gt_yaw=np.zeros_like(cols["gt_x"]))
    turned = dict(
        cols,
        gt_x=cols["gt_x"] * np.cos(0.8) + 3.0,
        gt_y=cols["gt_x"] * np.sin(0.8) - 1.0,
        gt_yaw=np.full_like(cols["gt_x"], 0.8),
    )
    a = prepare("plain", aligned_from(plain, robot), robot, "truth")
    b = prepare("turned", aligned_from(turned, robot), robot, "truth")
    np.testing.assert_allclose(b.ref_x_m, a.ref_x_m, rtol=0, atol=1e-12)
    assert np.ptp(a.ref_x_m) > 0.3  # the run moves (0.38 m)
    # a truth without y/yaw is used as it is
    bare = prepare("x", aligned_from(cols, robot), robot, "truth")
    np.testing.assert_allclose(bare.ref_x_m, a.ref_x_m, rtol=0, atol=1e-12)
