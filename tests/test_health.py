"""Health checks: a plausible estimate passes, each kind of implausible one is flagged."""

from __future__ import annotations

import dataclasses

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest
from conftest import aligned_from, robot_with_fdr, simulated

from slipcli.estimation.run import Method, estimate
from slipcli.evaluation.health import check_health
from slipcli.pipeline import run_estimate
from slipcli.robot import Robot


@pytest.fixture(scope="module")
def paper():
    aligned = aligned_from(simulated(scenario="paper", seed=2))
    return aligned, estimate(aligned, Robot(), Method.B)


def test_good_estimate_is_healthy(paper):
    aligned, est = paper
    health = check_health(est, aligned, Robot())
    assert health.ok and health.warnings == () and health.summary() == "ok"
    assert set(health.flags) == {
        "speed",
        "force",
        "fdr",
        "slip_bound",
        "stuck",
        "distance",
        "truth",
    }
    assert health.figures["max_wheel_speed_mps"] == pytest.approx(0.3, abs=0.02)
    assert 0.5 < health.figures["distance_ratio"] < 2


def _only(health, flag):
    assert [k for k, v in health.flags.items() if v] == [flag], health.flags
    assert len(health.warnings) == 1
    return health.warnings[0]


def test_speed_beyond_the_wheels(paper):
    aligned, est = paper
    fast = est.v_mps.copy()
    fast[100] = 4 * float(np.max(np.abs(est.v_wo_mps))) + 0.5
    text = _only(check_health(dataclasses.replace(est, v_mps=fast), aligned, Robot()), "speed")
    assert "over 3x the fastest wheel" in text and "diverged" in text


def test_force_beyond_friction(paper):
    aligned, est = paper
    limit = 1.5 * Robot().plant.mass_kg * 9.80665
    force = est.force_sum_n.copy()
    force[: force.size // 50] = 1.01 * limit  # 2 % of the samples
    health = check_health(dataclasses.replace(est, force_sum_n=force), aligned, Robot())
    text = _only(health, "force")
    assert f"mu M g = {limit:.3g} N" in text and "on 2.0% of the samples" in text
    force[: force.size // 50] = 0.99 * limit
    assert check_health(dataclasses.replace(est, force_sum_n=force), aligned, Robot()).ok


@pytest.mark.parametrize("value", [-0.5, 31.0 * 9.80665])
def test_fdr_outside_zero_to_weight(paper, value):
    aligned, est = paper
    fdr = est.fdr_n.copy()
    fdr[-1] = value
    text = _only(check_health(dataclasses.replace(est, fdr_n=fdr), aligned, Robot()), "fdr")
    assert "outside [0, M g = 300 N]" in text


def test_slip_stuck_at_a_bound(paper):
    aligned, est = paper
    slip = np.ones_like(est.slip_l)
    health = check_health(dataclasses.replace(est, slip_l=slip), aligned, Robot())
    assert "sits at its bound" in _only(health, "slip_bound")


def test_estimate_stuck_at_rest_while_wheels_turn(paper):
    aligned, est = paper
    still = est.v_mps.copy()
    moving = np.abs(est.v_wo_mps) > 0.1
    still[np.flatnonzero(moving)[::2]] = 0.0  # half of the moving time
    health = check_health(dataclasses.replace(est, v_mps=still), aligned, Robot())
    assert "stays at rest for" in _only(health, "stuck")
    assert 0.4 < health.figures["stuck_share"] < 0.6


def test_distance_against_the_wheels(paper):
    aligned, est = paper
    far = est.x_wo_m * 2.5
    bare = dataclasses.replace(aligned, truth=None)
    health = check_health(dataclasses.replace(est, x_m=far), bare, Robot())
    assert "(2.5x)" in _only(health, "distance")


def test_method_a_far_worse_than_wheel_odometry_warns():
    """On concrete the wheels barely slip: wheel odometry is close to the truth, while A with
    F_dr_hat 3 N too high falls behind (it holds the robot back every second it drives)."""
    aligned = aligned_from(simulated(scenario="paper", seed=2, terrain="concrete"))
    robot = robot_with_fdr(19.0)
    health = check_health(estimate(aligned, robot, Method.A), aligned, robot)
    assert health.flags["truth"]
    ratio = health.figures["rmse_m"] / health.figures["wheel_odometry_rmse_m"]
    assert ratio > 3 and any(f"{ratio:.3g}x wheel odometry's" in w for w in health.warnings)


def test_report_and_overview_carry_the_health(tmp_path):
    cols = simulated(scenario="paper", seed=2)
    cols["torque_l"] = cols["torque_l"] * 8  # a torque constant 8x too high
    cols["torque_r"] = cols["torque_r"] * 8
    pd.DataFrame(cols).to_csv(tmp_path / "log.csv", index=False)
    run = run_estimate(tmp_path / "log.csv", out_dir=tmp_path / "out", method="A")
    report = run.report
    # the traction bound (sre.py) keeps A on the wheels at any wheel speed, so the 8x force
    # no longer diverges it (11 m/s before); the force check names the torque constant
    assert not report["health"]["ok"] and report["health"]["flags"]["force"]
    assert any("torque_constant_nm_per_a" in w for w in report["warnings"])
    image = mpimg.imread(tmp_path / "out" / "overview.png")
    top = image[: image.shape[0] // 40, :, :3]
    red = (top[..., 0] > 0.8) & (top[..., 1] < 0.3) & (top[..., 2] < 0.3)
    assert red.sum() > 50  # the red note over the figure
