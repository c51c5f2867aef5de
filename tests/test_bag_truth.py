"""Planar truth read as it is (x, y, yaw), and its distance along the path: what tune-fdr's
truth reference and the report's along-track errors use."""

from __future__ import annotations

import numpy as np
from conftest import aligned_from, simulated

from slipcli.data import Truth
from slipcli.evaluation.tune import prepare
from slipcli.robot import Robot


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


def test_tune_truth_reference_does_not_depend_on_the_truth_frame():
    """The same straight run with its truth in a frame turned by 0.8 rad: tune-fdr fits
    against the same distances (before, a turned frame's x was fitted as the distance)."""
    cols = {k: v[:6001] for k, v in simulated(scenario="paper", seed=1).items()}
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
