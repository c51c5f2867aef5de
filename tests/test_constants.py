"""Shared estimator constants, each held by a behaviour it decides (issue 18: a mutation of
any of them fails a test; bench/mutants.py lists them and which test catches each).

The other constants are held elsewhere: MIN_UPDATE_STEPS, START_FORCE_SHARE,
FDR_GAIN_INTERVAL_S and the still threshold in test_sre_rest.py, the creep band in
test_creep.py. The tests here read no constant from the module they check: the values
they expect are written out, so a changed constant shows as a failure.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import aligned_from, simulated

from slipcli.data import Aligned
from slipcli.estimation.dfo import encoder_quantum_rad
from slipcli.estimation.run import Method, estimate
from slipcli.robot import Robot


def test_a_fine_encoder_is_an_encoder_and_float_rounding_is_not():
    """The quantum floor lies between logged-float rounding (0.2 urad here) and the finest
    encoder slipcli takes as one (1.5 urad: 22 bits a motor turn): steps below 1 urad are
    rounding, steps above it counts."""
    counts = np.floor(np.linspace(0.0, 3e-3, 5000) / 1.5e-6)  # 0 or 1 count a step
    fine = counts * 1.5e-6
    assert encoder_quantum_rad((fine,), 0.0) == pytest.approx(1.5e-6, rel=1e-9)
    coarse = np.floor(np.linspace(0.0, 0.05, 5000) / 1e-4) * 1e-4
    rounding = 2e-7 * (np.arange(coarse.size) % 2)  # a logger's float rounding
    assert encoder_quantum_rad((coarse + rounding,), 0.0) == pytest.approx(1e-4, rel=1e-2)


# --- kalman / smoothed: where the noise levels are fitted, the filter's macro step --------


def _fuse_spied(monkeypatch, seconds: float, vo_rate_hz: float, dt_s: float = 0.01):
    """Run `fuse` on a constant-speed log with the level fit replaced by a spy; returns the
    tuning stretch's last sample time and the full run's segment boundaries (samples)."""
    from slipcli.estimation import fusion
    from slipcli.estimation.kalman import Model
    from slipcli.robot import NoiseSettings

    seen = {}

    def spy_fit(seg, model, start, free):
        seen["tune_end_s"] = seg.bounds[-1] * dt_s
        return start, 0.0

    real_forward = fusion.forward

    def spy_forward(seg, model, levels):
        seen["bounds"] = seg.bounds.copy()
        return real_forward(seg, model, levels)

    monkeypatch.setattr(fusion, "fit_levels", spy_fit)
    monkeypatch.setattr(fusion, "forward", spy_forward)
    n = int(round(seconds / dt_s)) + 1
    t = np.arange(n) * dt_s
    speed = np.full(n, 0.3)
    vo_t = np.arange(0.0, seconds, 1.0 / vo_rate_hz) + 0.5 * dt_s
    model = Model(30.6, 0.0, 0.3, 16.0, 0.01, 3.0, 0.01, 0.01)
    fusion.fuse(t, dt_s, 0, np.full(n, 16.0), speed, np.zeros(n, dtype=bool), model,
                vo_t, 0.3 * vo_t, None, NoiseSettings(), smoothed=False)  # fmt: skip
    return seen


def test_noise_levels_are_fitted_on_the_first_120_s_or_120_poses(monkeypatch):
    """kalman.py: the levels are fitted on the log's start up to its 120th VO pose, on at
    least 120 s (or the whole log), then the whole log is filtered with them."""
    fast_vo = _fuse_spied(monkeypatch, 200.0, 10.0)  # 120th pose at 12 s: 120 s
    assert fast_vo["tune_end_s"] == pytest.approx(120.0, abs=0.011)
    slow_vo = _fuse_spied(monkeypatch, 500.0, 0.5)  # 120th pose at 240 s
    assert slow_vo["tune_end_s"] == pytest.approx(240.0, abs=0.011)
    short = _fuse_spied(monkeypatch, 60.0, 10.0)  # shorter than 120 s: all of it
    assert short["tune_end_s"] == pytest.approx(60.0, abs=0.011)


def test_the_filter_steps_in_20_ms_segments_cut_at_each_pose(monkeypatch):
    seen = _fuse_spied(monkeypatch, 5.0, 2.0, dt_s=1e-3)
    poses = {1 + 500 * j for j in range(10)}  # the first sample after each pose
    assert set(seen["bounds"].tolist()) == set(range(0, 5001, 20)) | poses  # 20 ms at 1 kHz


def test_kalman_learns_vo_s_frame_from_every_pose_not_the_first_alone():
    """VO's frame offset o: a first pose 5 cm off should be outvoted by the others.
    Measured before main 3b73f29: rmse 3.5 mm clean, 8.7 mm with the bad first pose; after
    it (slip-ratio state): 2.1 mm clean, 47 mm bad: o anchored on the first pose alone, and
    process noise while standing let x take the second pose's -50 mm (and the level fit
    explain it by a 130x white acceleration). Now (no process noise at rest, o's prior the
    median of the first poses near the start, fusion.frame_prior): 2.1 mm clean, 5.6 mm
    bad; with the median prior alone 5.2 mm, with the rest fix alone 14.8 mm."""
    cols = simulated(scenario="paper", seed=5)
    aligned = aligned_from(cols)
    x = aligned.vo.x_m.copy()
    x[0] += 0.05
    bad_first = dataclasses.replace(aligned, vo=dataclasses.replace(aligned.vo, x_m=x))
    clean = _rmse_vs_truth(estimate(aligned, Robot(), Method.KALMAN), aligned)
    shifted = _rmse_vs_truth(estimate(bad_first, Robot(), Method.KALMAN), aligned)
    assert clean < 0.005
    assert shifted < 0.012


def _rmse_vs_truth(est, aligned) -> float:
    truth = aligned.truth
    gt = np.interp(est.time_s, truth.time_s, truth.x_m)
    return float(np.sqrt(np.mean((est.x_m - est.x_m[0] - (gt - gt[0])) ** 2)))


def test_kalman_holds_a_standing_robot_still():
    """Zero-velocity updates where both wheels are slower than max(still threshold, 1 mm/s):
    where the simulated robot stands (|V| < 1 mm/s), kalman's speed stays below 2 mm/s rms
    (measured 1.1 mm/s; with a 0.1 mm/s floor, 8.5 mm/s)."""
    cols = simulated(scenario="paper", seed=5)
    aligned = aligned_from(cols)
    est = estimate(aligned, Robot(), Method.KALMAN)
    truth_v = np.interp(est.time_s, aligned.truth.time_s, aligned.truth.v_mps)
    standing = np.abs(truth_v) < 1e-3
    assert standing.mean() > 0.2
    assert np.sqrt(np.mean(est.v_mps[standing] ** 2)) < 2e-3


def test_kalman_does_not_hold_a_robot_crawling_at_3_mm_s():
    """Wheels turning at 3 mm/s (above the 1 mm/s floor) against exactly F_dr, no VO: the
    estimate moves (measured 15 mm in 10 s, the slip state takes the rest of the wheels'
    30 mm); a floor above 3 mm/s would hold it at rest (0.06 mm)."""
    robot = Robot()
    p = robot.plant
    c, q14 = p.r_over_g_m, 2 * np.pi / 16384
    t = np.arange(10001) * 1e-3
    angle = np.floor(3e-3 * t / c / q14) * q14
    torque = np.full(t.size, p.driving_resistance_n / 2 * c + p.coulomb_nm
                     + p.viscous_nms_per_rad * 3e-3 / c)  # fmt: skip
    aligned = Aligned("crawl", t, 1e-3, torque, torque.copy(), angle, angle.copy())
    est = estimate(aligned, robot, Method.KALMAN)
    assert est.x_wo_m[-1] == pytest.approx(0.030, abs=1e-4)
    assert est.x_m[-1] - est.x_m[0] > 0.010


def test_kalman_fits_the_vo_noise_of_a_log_without_covariances():
    """noise.vo_std_m auto, and no per-pose covariance: the level is fitted around its guess
    (a prior of 0.3 decades). The simulated VO noise is 3 mm; measured fit 2.6 mm (a prior
    of 0.03 decades holds the guess, 4.6 mm). A looser prior (3 decades) fits the same 2.6
    mm here; the 1 mm runs below tell that direction."""
    aligned = aligned_from(simulated(scenario="paper", seed=7))
    no_cov = dataclasses.replace(aligned, vo=dataclasses.replace(aligned.vo, std_m=None))
    est = estimate(no_cov, Robot(), Method.KALMAN)
    assert 0.002 < est.noise["vo_std_m"] < 0.00375


@pytest.mark.parametrize("seed", [1, 3, 7])
def test_kalman_fits_a_1_mm_vo_noise_without_wandering_off(seed):
    """The VO noise's prior is 0.3 decades (fusion.PRIOR_DECADES) because the innovation
    likelihood is nearly flat in it: on 1 mm VO noise without per-pose covariances the fit
    lands within 15 % of 1 mm (measured 0.98, 1.07, 1.05 mm for seeds 1, 3, 7); a prior of
    3 decades lets it slide to 0.17, 0.80, 0.59 mm (and rmse 1.54 -> 1.90 mm on seed 1)."""
    aligned = aligned_from(simulated(scenario="paper", seed=seed, vo_noise_m=0.001))
    no_cov = dataclasses.replace(aligned, vo=dataclasses.replace(aligned.vo, std_m=None))
    est = estimate(no_cov, Robot(), Method.KALMAN)
    assert est.noise["vo_std_m"] == pytest.approx(0.001, rel=0.15)


@pytest.mark.parametrize("seed", [1, 2])
def test_smoothed_recovers_fdr_when_the_robot_file_is_14_n_off(seed):
    """F_dr's prior std is 0.3 F_dr_hat0 (at least 1 % of M g): a robot file saying 30 N
    on a 16 N log is corrected by the VO poses. Measured (seeds 1, 2): rmse 1.05, 1.58 mm
    and median F_dr_hat 16.13, 16.20 N; with a 0.03 share (the 3 N floor) 2.55, 2.50 mm
    and 16.35, 20.80 N. (With the right 16 N in the file the tighter prior does better:
    that direction only a wrong file shows.)"""
    aligned = aligned_from(simulated(scenario="paper", seed=seed))
    plant = dataclasses.replace(Robot().plant, driving_resistance_n=30.0)
    robot = dataclasses.replace(Robot(), plant=plant)
    est = estimate(aligned, robot, Method.SMOOTHED)
    assert _rmse_vs_truth(est, aligned) < 0.002
    truth_fdr = np.interp(est.time_s, aligned.truth.time_s, aligned.truth.fdr_n)
    assert np.median(est.fdr_n) == pytest.approx(np.median(truth_fdr), abs=0.3)


def test_vo_along_the_path_where_the_wheels_stand_is_projected_on_the_heading():
    """planar.vo_along_track: where the dead-reckoned chord between two poses is shorter
    than MIN_CHORD_M (wheels standing: chord 0) VO's displacement is projected on the
    heading, elsewhere on the chord and scaled to the path. With no floor (0) the standing
    intervals divide 0 by 0. The floor's value does not matter between 1e-4 and 1e-2 m (or
    always the heading): planar rmse within 0.1 mm on figure8, square and skid_turns."""
    from slipcli.data import VoTrack
    from slipcli.estimation.planar import vo_along_track

    t = np.arange(201) * 0.01
    x_wo = np.minimum(t, 1.0) * 0.1  # 0.1 m in the first second, then standing
    yaw = np.full(t.size, 0.5)
    along = np.array([0.0, 0.1, 0.102, 0.101])  # VO creeps 2 mm, then 1 mm back
    vo = VoTrack(np.array([0.0, 1.0, 1.5, 2.0]), along * np.cos(0.5), along * np.sin(0.5),
                 np.full(4, 0.5))  # fmt: skip
    side = np.array([-np.sin(0.5), np.cos(0.5)]) * 0.003  # 3 mm across the heading: ignored
    vo.x_m[2:] += side[0]
    vo.y_m[2:] += side[1]
    np.testing.assert_allclose(vo_along_track(vo, t, x_wo, yaw), along, rtol=0, atol=1e-12)
