"""The observer's creep band (issue 12 cause 5): below plant.coulomb_creep_rad_s a turning
wheel's friction is the value in [0, T_fr] sgn(omega) nearest the residual torque, not the
full T_fr sgn(omega)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import aligned_from, simulated
from test_sre_rest import _creeping_log

from slipcli.errors import ConfigError
from slipcli.estimation.dfo import driving_force, driving_force_reference
from slipcli.estimation.run import Method, estimate, observe
from slipcli.robot import Robot, load_robot

C = 0.05 / 31  # r/G


def _full_coulomb(robot: Robot) -> Robot:
    """The paper's eq. (1) down to the still threshold: no creep band."""
    return dataclasses.replace(robot, plant=dataclasses.replace(robot.plant, coulomb_creep_rad_s=0))


@pytest.fixture(scope="module")
def stop_and_go():
    cols = simulated(scenario="stop_and_go", seed=2, terrain="concrete", vo_rate_hz=1.0)
    return cols, aligned_from(cols)


def test_creep_band_is_the_robot_key_in_wheel_speed():
    left, _ = observe(_creeping_log(1.5e-3), Robot())
    assert left.creep_mps == pytest.approx(1.5 * C, rel=1e-12)  # 2.42 mm/s
    paper = observe(_creeping_log(1.5e-3), _full_coulomb(Robot()))[0]
    assert left.still_mps == paper.still_mps and paper.creep_mps == 0.0


def test_creeping_wheel_without_torque_has_no_phantom_force():
    """1.5 mm/s creep, zero torque: full Coulomb makes -T_fr G/r per wheel (-28.5 N in all);
    in the creep band friction absorbs the residual, all but the inertial kick J omega_dot of
    each new count (one quantum per ~1 s here, 0.21 N at most)."""
    aligned = _creeping_log(1.5e-3)
    late = aligned.time_s > 0.5
    banded = estimate(aligned, Robot(), Method.A).force_sum_n
    paper = estimate(aligned, _full_coulomb(Robot()), Method.A).force_sum_n
    assert np.max(np.abs(banded[late])) < 0.25
    np.testing.assert_allclose(paper[late], -2 * 0.023 / C, rtol=0.02)


@pytest.mark.parametrize(
    ("torque_nm", "force_n"),
    [
        (0.01, 0.0),  # friction absorbs a residual below T_fr in the direction of turning
        (-0.01, -0.01 / C),  # but never helps the turning: a braking residual stays a force
        (0.03, (0.03 - 0.023) / C),  # above T_fr: eq. (1), full Coulomb
    ],
)
@pytest.mark.parametrize("reference_path", [False, True])
def test_friction_in_the_band_opposes_the_turning(torque_nm, force_n, reference_path):
    aligned = _creeping_log(1.5e-3)
    aligned = dataclasses.replace(
        aligned,
        torque_l_nm=np.full(aligned.time_s.size, torque_nm),
        torque_r_nm=np.full(aligned.time_s.size, torque_nm),
    )
    left, right = observe(aligned, Robot(), reference=reference_path)
    late = aligned.time_s > 0.5
    assert np.all(np.abs(left.wheel_speed_mps[late]) <= left.creep_mps)
    # to the inertial kick J omega_dot of each new count (0.10 N measured)
    np.testing.assert_allclose(left.force_n[late], force_n, rtol=0, atol=0.15)
    np.testing.assert_array_equal(left.force_n, right.force_n)


def test_no_phantom_force_where_the_simulated_robot_rests(stop_and_go):
    """The simulator's friction is T_fr tanh(omega / 0.5 rad/s): at rest the wheels creep
    and the true sum F_x stays within the static resistance. Full Coulomb gives -23.6 N there
    (beyond F_dr = 15.5-16.5 N, a force that would start the body); the band gives 0."""
    cols, aligned = stop_and_go
    robot = Robot()
    gt_v = np.interp(aligned.time_s, aligned.truth.time_s, aligned.truth.v_mps)
    rest = np.abs(gt_v) < 1.5e-3  # the simulated body creeps up to 1.2 mm/s at rest
    banded, paper = observe(aligned, robot), observe(aligned, _full_coulomb(robot))
    creeping = rest & (np.abs(banded[0].wheel_speed_mps) > banded[0].still_mps)
    assert rest.mean() > 0.2 and creeping.sum() > 1000
    f_band = banded[0].force_n + banded[1].force_n
    f_paper = paper[0].force_n + paper[1].force_n
    assert np.max(np.abs(f_paper[rest])) > 20.0  # the phantom force is there without the band
    assert np.max(np.abs(f_band[rest])) < np.min(cols["gt_fdr"])
    # where the wheels turn faster than the band, eq. (1) is unchanged, to the bit
    for b, p in zip(banded, paper, strict=True):
        turning = np.abs(b.wheel_speed_mps) > b.creep_mps
        assert turning.mean() > 0.5
        np.testing.assert_array_equal(b.force_n[turning], p.force_n[turning])


def test_compiled_observer_matches_literal_loop_in_the_creep_band(stop_and_go):
    _, aligned = stop_and_go
    robot = Robot()
    creep_mps = robot.plant.coulomb_creep_rad_s * C
    args = (aligned.torque_l_nm, aligned.angle_l_rad, aligned.dt_s, 0.01, robot.plant, 6.2e-5)
    fast = driving_force(*args, creep_mps)
    ref = driving_force_reference(*args, creep_mps)
    np.testing.assert_allclose(fast.force_n, ref.force_n, rtol=0, atol=1e-9)
    band = np.abs(ref.wheel_speed_mps) <= creep_mps
    assert np.count_nonzero(band & (np.abs(ref.wheel_speed_mps) > 6.2e-5)) > 0
    assert fast.creep_mps == ref.creep_mps == creep_mps


def test_negative_creep_speed_is_refused(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text("robot:\n  coulomb_creep_rad_s: -1\n")
    with pytest.raises(
        ConfigError, match=r"robot.yaml:2: robot.coulomb_creep_rad_s: must be >= 0, got -1$"
    ):
        load_robot(path)
