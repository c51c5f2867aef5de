"""Planar motion: the planar plant's truth, the heading filter and smoother, the planar layer
over the longitudinal estimate, the 2-D scores (against evo's APE) and the TUM pose."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from conftest import aligned_from, simulated

from slipcli.data import VoTrack
from slipcli.errors import ConfigError
from slipcli.estimation import run as run_module
from slipcli.estimation.heading import SCALE_PRIOR_STD, estimate_heading, wrap
from slipcli.estimation.planar import (
    dead_reckon,
    heading_of,
    planar_layer,
    vo_along_track,
    wheel_yaw,
)
from slipcli.estimation.run import Method, estimate, observe
from slipcli.evaluation.planar import (
    PlanarScored,
    planar_errors,
    planar_metrics,
    planar_tracks,
    planar_truth,
)
from slipcli.pipeline import run_estimate
from slipcli.robot import HeadingSettings, Plant, Robot, load_robot
from slipcli.sim.planar import DIFF_DRIVE, SKID_STEER

C = Plant().r_over_g_m


def _wheel_rate(cols: dict, width: float = 0.4) -> np.ndarray:
    return np.gradient(cols["enc_r"] - cols["enc_l"], cols["t"]) * C / width


# ---- the planar plant -----------------------------------------------------------------


def test_planar_truth_is_the_integral_of_speed_along_heading():
    cols = simulated(scenario="figure8", seed=1)
    t, yaw = cols["t"], cols["gt_yaw"]
    mid = 0.5 * (yaw[1:] + yaw[:-1])
    v_mid = 0.5 * (cols["gt_v"][1:] + cols["gt_v"][:-1])
    x = np.concatenate(([0.0], np.cumsum(v_mid * np.cos(mid) * np.diff(t))))
    y = np.concatenate(([0.0], np.cumsum(v_mid * np.sin(mid) * np.diff(t))))
    assert np.max(np.hypot(x - cols["gt_x"], y - cols["gt_y"])) < 2e-4  # over ~11 m
    assert np.ptp(cols["gt_y"]) > 1.0 and np.ptp(np.unwrap(yaw)) > 5.0  # it does turn


def test_differential_drive_turn_in_place_follows_the_wheels():
    """No skid moment, no forward speed: the wheels' yaw rate is the body's (within 1 %)."""
    cols = simulated(scenario="square", seed=0)
    wz = np.gradient(cols["gt_yaw"], cols["t"])
    turning = (np.abs(wz) > 0.3) & (np.abs(cols["gt_v"]) < 1e-3)
    assert np.count_nonzero(turning) > 10_000
    ratio = np.median(_wheel_rate(cols)[turning] / wz[turning])
    assert ratio == pytest.approx(1.0, abs=0.01)
    # four quarter turns
    assert np.unwrap(cols["gt_yaw"])[-1] == pytest.approx(2 * np.pi, abs=0.15)


def test_slip_makes_arcs_wider_and_skid_steer_wider_still():
    """On alumina the wheels slip ~12 % at cruise: wheel yaw rate over the body's is
    1 / (1 - lambda) for a differential drive; skid-steer's lateral skidding adds more."""
    diff = simulated(scenario="figure8", seed=1)
    skid = simulated(scenario="skid_turns", seed=1)
    chis = []
    for cols in (diff, skid):
        wz = np.gradient(cols["gt_yaw"], cols["t"])
        arc = (np.abs(wz) > 0.1) & (cols["gt_v"] > 0.05)
        chis.append(np.median(_wheel_rate(cols)[arc] / wz[arc]))
    slip = np.median(0.5 * (diff["gt_slip_l"] + diff["gt_slip_r"])[diff["gt_v"] > 0.15])
    assert chis[0] == pytest.approx(1 / (1 - slip), rel=0.02)
    assert chis[1] > chis[0] + 0.2
    assert SKID_STEER.skid_moment_nm > DIFF_DRIVE.skid_moment_nm == 0.0


def test_gyro_reads_yaw_rate_plus_bias_and_vo_has_planar_noise():
    cols = simulated(scenario="figure8", seed=2, vo_noise_m=0.01)
    wz = np.gradient(cols["gt_yaw"], cols["t"])
    assert np.median(cols["imu_wz"] - wz) == pytest.approx(DIFF_DRIVE.gyro_bias_rad_s, abs=3e-4)
    rows = np.flatnonzero(np.isfinite(cols["vo_x"]))[1:]
    err = np.hypot(cols["vo_x"][rows] - cols["gt_x"][rows], cols["vo_y"][rows] - cols["gt_y"][rows])
    assert np.sqrt(np.mean(err**2)) == pytest.approx(0.01 * np.sqrt(2), rel=0.3)
    assert np.std(wrap(cols["vo_yaw"][rows] - cols["gt_yaw"][rows])) == pytest.approx(
        0.002, rel=0.3
    )


# ---- heading filter against a textbook implementation -----------------------------------


def _textbook(dt, rate, gyro, s_wheel, index, vo_yaw, h: HeadingSettings, p0_yaw, smooth):
    """Plain matrix Kalman filter and RTS smoother on [yaw, bias, scale error c] (numpy, per
    sample): the body's rate is (1 + c) Omega_w; with a gyro, the inverse-variance mean of
    gyro and wheels drives the yaw and their difference measures b + c Omega_w; without one
    b is inert (variance 1); the first VO pose sets the yaw exactly."""
    n = rate.size
    has_gyro = gyro is not None
    s_g = h.gyro_noise_rad_per_sqrt_s**2
    q_b = h.gyro_bias_walk_rad_s_per_sqrt_s**2 if has_gyro else 0.0
    q_c = h.wheel_yaw_scale_walk_per_sqrt_s**2
    x = np.zeros(3)
    p = np.diag([p0_yaw, 0.02**2 if has_gyro else 1.0, SCALE_PRIOR_STD**2])
    xs, ps, xp, pp, fs, us, qs = [], [], [], [], [], [], []
    for k in range(n):
        wg = s_wheel[k] / (s_g + s_wheel[k]) if has_gyro else 0.0
        fs.append(np.array([[1.0, -wg * dt, (1 - wg) * rate[k] * dt], [0, 1, 0], [0, 0, 1]]))
        us.append(np.array([((wg * gyro[k] if has_gyro else 0) + (1 - wg) * rate[k]) * dt, 0, 0]))
        qs.append(np.diag([(wg * s_g if has_gyro else s_wheel[k]) * dt, q_b * dt, q_c * dt]))
        if k > 0:
            x = fs[k - 1] @ x + us[k - 1]
            p = fs[k - 1] @ p @ fs[k - 1].T + qs[k - 1]
        xp.append(x.copy())
        pp.append(p.copy())
        if has_gyro:
            hm = np.array([[0.0, 1.0, rate[k]]])
            s = hm @ p @ hm.T + (s_g + s_wheel[k]) / dt
            kg = p @ hm.T / s
            x = x + (kg * (gyro[k] - rate[k] - hm @ x)).ravel()
            p = (np.eye(3) - kg @ hm) @ p
        for j in np.flatnonzero(index == k):
            hm = np.array([[1.0, 0.0, 0.0]])
            s = hm @ p @ hm.T + (h.vo_yaw_noise_rad**2 if j > 0 else 0.0)
            kg = p @ hm.T / s
            x = x + (kg * wrap(vo_yaw[j] - x[0])).ravel()
            p = (np.eye(3) - kg @ hm) @ p
        xs.append(x.copy())
        ps.append(p.copy())
    xs, ps = np.array(xs), np.array(ps)
    if smooth:
        for k in range(n - 2, -1, -1):
            c = ps[k] @ fs[k].T @ np.linalg.inv(pp[k + 1])
            xs[k] = xs[k] + c @ (xs[k + 1] - xp[k + 1])
            ps[k] = ps[k] + c @ (ps[k + 1] - pp[k + 1]) @ c.T
    return xs[:, 0], np.sqrt(ps[:, 0, 0]), xs[:, 1], xs[:, 2]


FIXED = HeadingSettings(
    wheel_yaw_rate_noise_rad_per_sqrt_s=2e-3,
    wheel_yaw_rate_error_ratio=0.05,
    gyro_noise_rad_per_sqrt_s=1e-3,
    vo_yaw_noise_rad=5e-3,
    wheel_yaw_scale_walk_per_sqrt_s=1e-3,
)


@pytest.mark.parametrize("with_gyro", [True, False])
@pytest.mark.parametrize("smooth", [False, True])
def test_heading_filter_equals_textbook_kalman_and_rts(with_gyro, smooth):
    rng = np.random.default_rng(7)
    n, dt = 400, 0.01
    rate = 0.3 * np.sin(np.arange(n) * 0.02) + 0.01 * rng.standard_normal(n)
    gyro = rate + 0.01 + 0.002 * rng.standard_normal(n) if with_gyro else None
    index = np.array([0, 57, 120, 121, 260, 399], dtype=np.int64)
    vo_yaw = wrap(np.cumsum(rate)[index] * dt + 3.0 + 0.01 * rng.standard_normal(index.size))
    h = FIXED
    got = estimate_heading(
        dt, rate, h, gyro_rad_s=gyro, vo_index=index, vo_yaw_rad=vo_yaw, smooth=smooth
    )
    s_wheel = h.wheel_yaw_rate_noise_rad_per_sqrt_s + h.wheel_yaw_rate_error_ratio * np.abs(rate)
    yaw, std, bias, scale = _textbook(dt, rate, gyro, s_wheel**2, index, vo_yaw, h, 10.0, smooth)
    np.testing.assert_allclose(got.yaw_rad, yaw, atol=1e-9)
    np.testing.assert_allclose(got.yaw_std_rad, std, atol=1e-9)
    np.testing.assert_allclose(got.wheel_yaw_scale, scale, atol=1e-9)
    if with_gyro:
        np.testing.assert_allclose(got.gyro_bias_rad_s, bias, atol=1e-9)
    assert abs(got.yaw_rad[-1]) > 3.0  # wrapped innovations, continuous output
    assert got.yaw_rad[0] == pytest.approx(vo_yaw[0], abs=1e-12)  # the first pose: exact


def test_heading_and_gyro_bias_recovered_on_a_figure8():
    cols = simulated(scenario="figure8", seed=5)
    a = aligned_from(cols)
    est = estimate(a, Robot(), Method.B)
    truth = planar_truth(est, a)
    err = wrap(est.planar.yaw_rad - truth["yaw_rad"])
    assert np.sqrt(np.mean(err**2)) < np.radians(0.15)  # measured 0.05 deg
    bias = est.planar.gyro_bias_rad_s[a.time_s > 20.0]
    assert np.median(bias) == pytest.approx(DIFF_DRIVE.gyro_bias_rad_s, abs=5e-4)
    # without the gyro: wheels (slip-corrected) and VO only, still well below wheel odometry
    cols.pop("imu_wz")
    a2 = aligned_from(cols)
    est2 = estimate(a2, Robot(), Method.B)
    e2 = wrap(est2.planar.yaw_rad - planar_truth(est2, a2)["yaw_rad"])
    wheels = planar_tracks(est2, a2, Robot())[1]
    e_wo = wrap(wheels.yaw_rad - planar_truth(est2, a2)["yaw_rad"])
    assert np.sqrt(np.mean(e2**2)) < 0.1 * np.sqrt(np.mean(e_wo**2))


# ---- planar layer ------------------------------------------------------------------------


def test_straight_line_log_gives_todays_x_within_1_um(monkeypatch):
    """A straight run (VO y = yaw = 0, identical wheels): B's x as with the first-pose
    projection of VO, and the planar x equal to it; y and yaw stay 0."""
    cols = simulated(scenario="paper", seed=3)
    vo = np.isfinite(cols["vo_x"])
    cols["vo_y"] = np.where(vo, 0.0, np.nan)
    cols["vo_yaw"] = np.where(vo, 0.0, np.nan)
    a = aligned_from(cols)
    est = estimate(a, Robot(), Method.B)
    monkeypatch.setattr(run_module, "_vo_along", lambda aligned, *_: aligned.vo.along_track_m())
    before = estimate(a, Robot(), Method.B)
    assert np.max(np.abs(est.x_m - before.x_m)) < 1e-6
    assert np.max(np.abs(est.planar.x_m - before.x_m)) < 1e-6
    assert np.max(np.abs(est.planar.y_m)) < 1e-6 and np.max(np.abs(est.planar.yaw_rad)) < 1e-9


def test_vo_along_track_is_the_arc_on_a_circle():
    """Exact VO on a 0.8 m circle every 1 s at 0.2 m/s: VO along the path is the arc length
    (the first pose's direction would fold it back after a quarter turn)."""
    t = np.arange(0, 20.001, 0.001)
    s = 0.2 * t
    yaw = s / 0.8
    x, y = dead_reckon(s, yaw)
    k = np.arange(0, t.size, 1000)
    vo = VoTrack(t[k], x[k], y[k], yaw[k])
    along = vo_along_track(vo, t, 0.97 * s, yaw)  # wheel odometry 3 % long: cancels
    np.testing.assert_allclose(along, s[k], atol=2e-6)
    assert abs(vo.along_track_m()[-1] - s[-1]) > 3.0


def test_turning_resistance_is_not_read_as_fdr():
    """skid_turns with its c_turn = 10 N s/rad and its ICR factor (about 1.6, measured in
    test_slip_makes_arcs_wider...) in the robot file: B's F_dr_hat is the straight F_dr
    (measured 15.99 N for 16 N, 15.56 N while c took the wheels' yaw rate instead of the
    gyro's); without c_turn, B reads turning as F_dr (measured 17.0 N)."""
    cols = simulated(scenario="skid_turns", seed=3, fdr_amplitude_n=0.0)
    a = aligned_from(cols)
    plain = estimate(a, Robot(), Method.B)
    robot = dataclasses.replace(
        Robot(),
        plant=dataclasses.replace(
            Plant(), turning_resistance_ns_per_rad=10.0, track_width_factor=1.6
        ),
    )
    turned = estimate(a, robot, Method.B)
    full = turned.update_full
    assert np.mean(turned.update_fdr_n[full]) == pytest.approx(16.0, abs=0.5)
    assert np.mean(plain.update_fdr_n[plain.update_full]) > 16.0 + 0.8


@pytest.mark.parametrize("scenario,seed", [("figure8", 11), ("square", 12), ("skid_turns", 13)])
def test_smoothed_planar_beats_vo_reset_and_wheel_heading(scenario, seed):
    """Issue 15's check on unseen runs (until `smoothed` merges: B's distance with the planar
    smoother): 2-D position RMSE below wheel odometry reset at each VO pose, heading RMSE
    below wheel odometry's."""
    cols = simulated(scenario=scenario, seed=seed, vo_noise_m=0.005)
    robot = Robot()
    a = aligned_from(cols, robot)
    est = estimate(a, robot, Method.B)
    left, right = observe(a, robot)
    speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
    head = heading_of(a, robot, *speeds, fused_vo=True, smooth=True)
    sm = planar_layer(a, robot, head, est.x_m, est.start_index, fused_vo=True, smooth=True)
    truth = planar_truth(est, a)
    tracks = {tr.name: planar_errors(tr, truth) for tr in planar_tracks(est, a, robot)}
    mine = planar_errors(PlanarScored("smoothed", sm.x_m, sm.y_m, sm.yaw_rad), truth)
    assert mine["position"]["rmse_m"] < tracks["vo_reset"]["position"]["rmse_m"]
    assert mine["heading"]["rmse_rad"] < tracks["wheel_odometry"]["heading"]["rmse_rad"]


# ---- outputs -----------------------------------------------------------------------------


def test_tum_pose_scored_by_evo_equals_report_rmse(tmp_path):
    evo_file = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics, sync

    cols = simulated(scenario="figure8", seed=6)
    from slipcli.report.files import write_table

    log = tmp_path / "f8.csv"
    write_table(cols, log)
    run = run_estimate(log, out_dir=tmp_path / "out", tum_out=tmp_path / "est.tum")
    truth = planar_truth(run.estimate, run.aligned)
    half = 0.5 * truth["yaw_rad"]
    gt = np.column_stack(
        [run.estimate.time_s, truth["x_m"], truth["y_m"], 0 * half, 0 * half, 0 * half]
        + [np.sin(half), np.cos(half)]
    )
    np.savetxt(tmp_path / "gt.tum", gt, fmt="%.9f")
    ref = evo_file.read_tum_trajectory_file(str(tmp_path / "gt.tum"))
    est = evo_file.read_tum_trajectory_file(str(tmp_path / "est.tum"))
    ref, est = sync.associate_trajectories(ref, est, max_diff=1e-4)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    rmse = ape.get_statistic(metrics.StatisticsType.rmse)
    report = run.report["tum"]["planar_position_rmse_m"]  # B's TUM track: its continuous one
    assert rmse == pytest.approx(report, rel=0.01)
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved["planar"]["tracks"]["vo_reset"]["position"]["rmse_m"] > 0
    assert (tmp_path / "out" / "path.png").stat().st_size > 10_000  # a turning run: top-down plot


@pytest.fixture(scope="module")
def planar_report(tmp_path_factory):
    """`estimate` (B) on a simulated square with a gyro: the report dictionary."""
    from slipcli.report.files import write_table

    folder = tmp_path_factory.mktemp("square")
    write_table(simulated(scenario="square", seed=31, terrain="concrete"), folder / "sq.csv")
    run = run_estimate(folder / "sq.csv", out_dir=folder / "out")
    return run.report, folder / "out"


def test_report_planar_block_names_the_fair_2d_baselines(planar_report):
    report, out = planar_report
    block = report["planar"]
    rmse = {k: v["position"]["rmse_m"] for k, v in block["tracks"].items()}
    head = {k: v["heading"]["rmse_rad"] for k, v in block["tracks"].items()}
    assert block["fair_baselines"] == ["wheel_odometry", "vo_reset"]
    best = min(("wheel_odometry", "vo_reset"), key=rmse.get)
    assert block["best_baseline"] == best
    assert block["improvement"] == pytest.approx(rmse[best] / rmse["estimate"])
    hbest = min(("wheel_odometry", "vo_reset"), key=head.get)
    assert block["heading_best_baseline"] == hbest
    assert block["heading_improvement"] == pytest.approx(head[hbest] / head["estimate"])
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "## Planar error vs truth (2-D)" in md
    section = md.split("## Planar error vs truth (2-D)")[1].splitlines()
    row = next(line for line in section if line.startswith("| estimate (B) |"))
    cells = [c.strip() for c in row.split("|")[2:-2]]
    assert float(cells[0]) == pytest.approx(rmse["estimate"], rel=1e-3)
    assert float(cells[2]) == pytest.approx(np.degrees(head["estimate"]), rel=1e-3)  # degrees
    assert float(cells[4]) == pytest.approx(
        block["tracks"]["estimate"]["along_track"]["rmse_m"], rel=1e-3
    )
    from slipcli.report.markdown import summary_text

    text = summary_text(report)
    assert "Planar error vs truth (2-D, vo frame)" in text and "heading:" in text


def test_batch_planar_columns_and_gates(planar_report):
    from slipcli.batch import Job, aggregates, parse_gate
    from slipcli.batch.summary import _row

    report, _ = planar_report
    row = _row(Job("sq.csv", "sq.csv", None, "B", "out"), report, "ok")
    est = report["planar"]["tracks"]["estimate"]
    assert row["planar_rmse_m"] == est["position"]["rmse_m"]
    assert row["heading_rmse_deg"] == pytest.approx(np.degrees(est["heading"]["rmse_rad"]))
    assert row["along_track_rmse_m"] == est["along_track"]["rmse_m"]
    assert row["planar_improvement"] == report["planar"]["improvement"]
    assert row["heading_improvement"] == report["planar"]["heading_improvement"]
    deg = row["heading_rmse_deg"]
    assert parse_gate(f"heading_rmse_deg > {deg * 0.9}").failed(row)
    assert not parse_gate(f"B:heading_rmse_deg > {deg * 1.1}").failed(row)
    assert parse_gate("planar_improvement < 1e6").failed(row)
    other = {**row, "heading_rmse_deg": 2 * deg, "planar_improvement": 0.5}
    worst = next(a for a in aggregates([row, other]) if a["run"] == "worst")
    assert worst["heading_rmse_deg"] == 2 * deg and worst["planar_improvement"] == 0.5
    straight = _row(Job("s.csv", "s.csv", None, "B", "out"), {**report, "planar": None}, "ok")
    assert straight["heading_rmse_deg"] is None
    assert parse_gate("heading_rmse_deg > 1").failed(straight)  # missing fails, as rmse_m


def test_trajectory_has_pose_columns_and_distance():
    cols = simulated(scenario="square", seed=0)
    a = aligned_from(cols)
    est = estimate(a, Robot(), Method.B)
    from slipcli.pipeline import trajectory_columns

    out = trajectory_columns(est, {})
    assert {"y", "yaw", "s"} <= set(out)
    np.testing.assert_allclose(out["x"], np.round(est.planar.x_m, 6))
    np.testing.assert_allclose(out["s"], np.round(est.x_m, 6))
    assert planar_metrics(est, a, Robot())["frame"] == "vo"


@pytest.mark.parametrize(
    "key,value,message",
    [
        ("track_width_m", 0, r"robot\.track_width_m: must be > 0"),
        ("track_width_factor", -1.5, r"robot\.track_width_factor: must be > 0"),
        ("turning_resistance_ns_per_rad", -2, r"turning_resistance_ns_per_rad: must be >= 0"),
    ],
)
def test_bad_planar_robot_keys(tmp_path, key, value, message):
    path = tmp_path / "robot.yaml"
    path.write_text(f"robot:\n  {key}: {value}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=message):
        load_robot(path)


def test_bad_heading_noise_key(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text("heading:\n  vo_yaw_noise_rad: 0\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"robot.yaml:2: heading\.vo_yaw_noise_rad: must be > 0"):
        load_robot(path)


@pytest.mark.parametrize("scenario,seed", [("figure8", 21), ("skid_turns", 22)])
def test_smoothed_method_beats_vo_reset_in_2d(scenario, seed):
    """Issue 15's done-when with the merged `smoothed` (bench_planar: median 3.2 mm against
    vo_reset's 15.0 mm on 18 runs): 2-D position and heading on unseen runs."""
    cols = simulated(scenario=scenario, seed=seed, vo_noise_m=0.005, terrain="concrete")
    robot = Robot()
    a = aligned_from(cols, robot)
    est = estimate(a, robot, Method("smoothed"))
    truth = planar_truth(est, a)
    tracks = {tr.name: planar_errors(tr, truth) for tr in planar_tracks(est, a, robot)}
    mine = tracks["estimate"]
    assert mine["position"]["rmse_m"] < 0.6 * tracks["vo_reset"]["position"]["rmse_m"]
    assert mine["heading"]["rmse_rad"] < tracks["wheel_odometry"]["heading"]["rmse_rad"]


@pytest.mark.parametrize("method", ["kalman", "smoothed"])
def test_y_and_yaw_std_cover_the_errors(method):
    """trajectory y_std, yaw_std (Kalman methods only): 2-sigma holds the truth's y about
    95 % of the time (measured 0.93 kalman, 0.96 smoothed) and its scale is the error's
    (rms error over median std: measured 1.1, 0.8)."""
    from slipcli.pipeline import trajectory_columns

    cols = simulated(scenario="figure8", seed=51, vo_noise_m=0.005)
    a = aligned_from(cols)
    est = estimate(a, Robot(), Method(method))
    truth = planar_truth(est, a)
    k = a.time_s > 1.0
    ey = (est.planar.y_m - truth["y_m"])[k]
    std = est.planar.y_std_m[k]
    assert np.mean(np.abs(ey) < 2 * std) > 0.88
    assert 0.6 < np.sqrt(np.mean(ey**2)) / np.median(std) < 1.6
    eyaw = wrap(est.planar.yaw_rad - truth["yaw_rad"])[k]
    assert np.mean(np.abs(eyaw) < 2 * est.planar.yaw_std_rad[k]) > 0.9
    out = trajectory_columns(est, {})
    np.testing.assert_allclose(out["y_std"], np.round(est.planar.y_std_m, 6))
    np.testing.assert_allclose(out["yaw_std"], np.round(est.planar.yaw_std_rad, 6))
    assert "y_std" not in trajectory_columns(estimate(a, Robot(), Method.B), {})


def test_heading_without_vo_or_gyro_is_wheel_odometry_yaw():
    """A on wheels alone: the heading integrates the encoder increments exactly (the
    observer's low-passed V_w, which lags by tau, was 0.1 deg off on squares)."""
    cols = simulated(scenario="square", seed=42)
    cols.pop("imu_wz")
    a = aligned_from(cols)
    est = estimate(a, Robot(), Method.A)
    np.testing.assert_allclose(est.planar.yaw_rad, wheel_yaw(a, Robot()), atol=1e-12, rtol=0)


def test_heading_fit_finds_gyro_noise_vo_noise_and_skid_steer_scale():
    """Auto levels on an uncalibrated skid-steer (chi = 1 in the robot file): the fitted gyro
    noise is the simulator's 6.3e-5 rad/sqrt(s) (measured 5.6e-5), VO yaw noise its 2 mrad
    (measured 2.5), and the wheel-rate scale state the body's yaw rate over the wheels'
    (measured 1 + c = 0.47 against 0.54, the median over arcs); numbers in the robot file
    are used as they are."""
    cols = simulated(scenario="skid_turns", seed=41)
    wz = np.gradient(cols["gt_yaw"], cols["t"])
    arc = np.abs(wz) > 0.1
    ratio = np.median(wz[arc] / _wheel_rate(cols)[arc])
    a = aligned_from(cols)
    left, right = observe(a, Robot())
    speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
    head = heading_of(a, Robot(), *speeds, fused_vo=True, smooth=True)
    assert head.levels["gyro_noise_rad_per_sqrt_s"] == pytest.approx(0.002 * np.sqrt(1e-3), rel=0.5)
    assert head.levels["vo_yaw_noise_rad"] == pytest.approx(0.002, rel=0.35)
    assert 1 + np.median(head.wheel_yaw_scale) == pytest.approx(ratio, abs=0.1)
    fixed = dataclasses.replace(Robot(), heading=FIXED)
    levels = heading_of(a, fixed, *speeds, fused_vo=True, smooth=True).levels
    assert levels["vo_yaw_noise_rad"] == FIXED.vo_yaw_noise_rad
    assert levels["wheel_yaw_rate_error_ratio"] == FIXED.wheel_yaw_rate_error_ratio
