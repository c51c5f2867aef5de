"""VO's clock against the wheels' (estimation/vo_clock.py) and the filter's clocks
(kalman.py): a VO delay injected into simulated runs is recovered and compensated; a log
that cannot tell one gets none."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import aligned_from, robot_with_fdr, simulated

from slipcli.data import Aligned
from slipcli.estimation import run as run_module
from slipcli.estimation.fusion import vo_std_guess
from slipcli.estimation.run import Method, estimate
from slipcli.estimation.vo_clock import vo_time_offset
from slipcli.robot import Robot, with_overrides


def _delayed(aligned: Aligned, delay_s: float) -> Aligned:
    """`aligned` with VO's stamps delay_s late: the pose of time t stamped t + delay_s."""
    vo = dataclasses.replace(aligned.vo, time_s=aligned.vo.time_s + delay_s)
    return dataclasses.replace(aligned, vo=vo)


def _clock(aligned: Aligned, robot: Robot):
    left, right = run_module.observe(aligned, robot)
    _, x_wo = run_module.wheel_odometry(aligned, left, right)
    vo = aligned.vo
    z = vo.x_m - vo.x_m[0]  # a straight run: VO's x is the path
    std = vo_std_guess(z, np.interp(vo.time_s, aligned.time_s, x_wo))
    return vo_time_offset(aligned.time_s, x_wo, vo.time_s, z, std, robot.plant.mass_kg,
                          robot.plant.driving_resistance_n)  # fmt: skip


def _run(terrain: str) -> tuple[Aligned, Robot]:
    cols = simulated(scenario="stop_and_go", seed=2, terrain=terrain, vo_rate_hz=2.0,
                     vo_noise_m=0.003, fdr_n=14.0)  # fmt: skip
    robot = robot_with_fdr(0.8 * 14.0)
    return aligned_from(cols, robot), robot


def _rmse_mm(x: np.ndarray, aligned: Aligned) -> float:
    truth = aligned.truth
    return 1e3 * float(np.sqrt(np.mean((x - np.interp(aligned.time_s, truth.time_s,
                                                      truth.x_m)) ** 2)))  # fmt: skip


@pytest.mark.parametrize("delay_s", [0.06, -0.04])
def test_an_injected_vo_delay_is_recovered_on_firm_ground(delay_s):
    """Concrete, stop and go, VO 2 Hz 3 mm. Measured: 60 ms -> 60.9 +- 3.8 ms, -40 ms ->
    -38.6 +- 3.9 ms (used after the significance shrink)."""
    aligned, robot = _run("concrete")
    clock = _clock(_delayed(aligned, delay_s), robot)
    assert clock.status == "estimated"
    assert abs(clock.offset_s - delay_s) < 0.006
    assert abs(clock.fitted_s - delay_s) < 3.0 * clock.std_s


def test_no_delay_is_taken_where_there_is_none():
    """Measured on the same run without a delay: 1.0 +- 2.8 ms fitted, not significant."""
    aligned, robot = _run("concrete")
    clock = _clock(aligned, robot)
    assert clock.status == "not significant" and clock.offset_s == 0.0
    assert abs(clock.fitted_s) < 0.005


def test_slip_that_follows_traction_is_not_taken_for_a_delay():
    """Alumina: at each start the wheels slip more, so VO trails them as if late (fitted 39
    ms where there is no delay); the traction slip's share (vo_clock docstring, 25 ms here)
    keeps it from counting. Without that share it would count (39 > 3 x 3.5 ms)."""
    aligned, robot = _run("alumina")
    clock = _clock(aligned, robot)
    assert clock.fitted_s > 0.02  # the confound is there
    assert clock.status == "not significant" and clock.offset_s == 0.0
    stiff = with_overrides(robot, driving_resistance_n=1e5)  # the traction share ~0
    assert _clock(aligned, stiff).status == "estimated"  # so the share is what holds it


def test_a_log_that_cannot_tell_gets_no_offset():
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 60.0, 0.001)
    x_wo = 0.3 * t  # constant speed: a delay is a frame offset
    t_vo = np.arange(1.0, 59.0, 0.5)
    z = 0.3 * (t_vo - 0.05) + 0.002 * rng.standard_normal(t_vo.size)
    clock = vo_time_offset(t, x_wo, t_vo, z, 0.002, 30.0, 14.0)
    assert clock.offset_s == 0.0 and clock.status == "no speed change"
    few = vo_time_offset(t, x_wo, t_vo[:5], z[:5], 0.002, 30.0, 14.0)
    assert few.offset_s == 0.0 and few.status == "few poses"


@pytest.mark.parametrize("method", [Method.KALMAN, Method.SMOOTHED])
def test_kalman_compensates_a_late_vo(method):
    """VO stamped 60 ms late on concrete: the offset estimated from the log (auto) against
    the stamps taken as logged (noise.vo_delay_s: 0). Measured: kalman 1.40 vs 9.79 mm,
    smoothed 1.48 vs 9.52 mm (the same run with VO on time: 1.67 and 1.41 mm); the
    report's levels say the offset used."""
    aligned, robot = _run("concrete")
    late = _delayed(aligned, 0.06)
    auto = estimate(late, robot, method)
    trusted = dataclasses.replace(robot, noise=dataclasses.replace(robot.noise, vo_delay_s=0.0))
    as_logged = estimate(late, trusted, method)
    assert auto.noise["vo_delay_s"] == pytest.approx(0.06, abs=0.006)
    assert as_logged.noise["vo_delay_s"] == 0.0
    assert _rmse_mm(auto.x_m, late) < 2.0
    assert _rmse_mm(as_logged.x_m, late) > 5.0


def test_the_robot_file_sets_the_delay_and_its_range_is_checked():
    from slipcli.robot import RobotFileError, robot_from_mapping

    robot = robot_from_mapping({"noise": {"vo_delay_s": -0.05}}, "r.yaml", {})
    assert robot.noise.vo_delay_s == -0.05
    assert robot_from_mapping({}, "r.yaml", {}).noise.vo_delay_s == "auto"
    for bad in (2.0, "soon"):
        with pytest.raises(RobotFileError, match="vo_delay_s"):
            robot_from_mapping({"noise": {"vo_delay_s": bad}}, "r.yaml", {})
