"""The `kalman` filter and `smoothed` smoother: against a textbook implementation, against
the batch least-squares solution, and on simulated runs with known truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg
from conftest import aligned_from, robot_with_fdr, simulated

from slipcli.data import Aligned, VoTrack
from slipcli.errors import ConfigError
from slipcli.estimation import kalman
from slipcli.estimation.baselines import CAUSAL, vo_baselines
from slipcli.estimation.kalman import Levels, Model, Segments, forward
from slipcli.estimation.rts import smooth
from slipcli.estimation.run import Method, estimate
from slipcli.robot import NoiseSettings, Robot, robot_from_mapping

MASS = 30.0
LEVELS = Levels(
    vo_std_m=0.005,
    accel_mps2_per_rthz=0.05,
    fdr_walk_n_per_rts=0.3,
    wheel_speed_std_mps=0.004,
    slip_gain=0.7,
    zupt_std_mps=0.001,
    slip_walk_per_rts=0.01,
)
MODEL = Model(MASS, 0.0, 0.4, 15.0, 0.05, 3.0, 0.02, 0.01, slip0=0.03)


def _segments(
    n_seg: int = 120, seed: int = 0, rest_from: int | None = None, first_vo: int = 3
) -> Segments:
    """Synthetic segments of 10 ms with VO every 7th boundary from `first_vo`."""
    rng = np.random.default_rng(seed)
    length = np.full(n_seg, 0.01)
    mean_u = 15.0 + 5.0 * np.sin(np.arange(n_seg) / 9.0)
    still = np.zeros(n_seg, dtype=bool)
    wheel = 0.4 + 0.02 * rng.standard_normal(n_seg)
    if rest_from is not None:
        mean_u[rest_from:] = -5.0
        still[rest_from:] = True
        wheel[rest_from:] = 0.0
    nb = n_seg + 1
    kind = np.zeros(nb, dtype=np.int64)
    kind[first_vo::7] = 2
    kind[first_vo] = 1
    z = np.where(kind > 0, 0.004 * np.arange(nb) + 0.005 * rng.standard_normal(nb), 0.0)
    back = np.where(kind > 0, rng.uniform(0, 0.001, nb), 0.0)
    return Segments(
        bounds=np.arange(nb, dtype=np.int64) * 10,
        length_s=length,
        sum_u=mean_u * length,
        sum_wu=mean_u * length**2 / 2,
        mean_u=mean_u,
        still=still,
        wheel_end=wheel,
        vo_kind=kind,
        vo_z=z,
        vo_back_s=back,
        vo_var=np.full(nb, np.nan),
    )


def _van_loan(t: float, sgn: float, lv: Levels) -> tuple[np.ndarray, np.ndarray]:
    """Phi and Q of the continuous model by Van Loan's matrix exponential (textbook)."""
    a = np.zeros((5, 5))
    a[0, 1], a[1, 2] = 1.0, -sgn / MASS
    qc = np.diag([0.0, lv.accel_mps2_per_rthz**2, lv.fdr_walk_n_per_rts**2,
                  lv.slip_walk_per_rts**2, 0.0])  # fmt: skip
    big = np.zeros((10, 10))
    big[:5, :5], big[:5, 5:], big[5:, 5:] = -a, qc, a.T
    e = scipy.linalg.expm(big * t)
    phi = e[5:, 5:].T
    return phi, phi @ e[:5, 5:]


def _textbook(seg: Segments, model: Model, lv: Levels):
    """A plain Kalman filter with numpy matrices, one step per segment (same model)."""
    framed = model.frame0_std_m > 0  # o's prior given, else from the first pose
    x = np.array([model.x0_m, model.v0_mps, model.fdr0_n, model.slip0,
                  model.frame0_m if framed else 0.0])  # fmt: skip
    p = np.diag([1e-12, model.v0_std_mps**2, model.fdr0_std_n**2, model.slip0_std**2,
                 model.frame0_std_m**2 if framed else kalman.VO_FRAME_STD_M**2])  # fmt: skip
    eye = np.eye(5)

    def update(x, p, h, z, r):
        h = np.asarray(h, dtype=float).reshape(1, 5)
        s = h @ p @ h.T + r
        k = p @ h.T / s
        y = z - (h @ x)[0]
        return x + k[:, 0] * y, (eye - k @ h) @ p, y, s[0, 0]

    ms, ps, rests, nll = [x], [p], [], 0.0
    for j in range(seg.length_s.size):
        v, f = x[1], x[2]
        rest = bool(seg.still[j] and abs(seg.mean_u[j]) <= max(f, 0) and abs(v) <= 0.01)
        sgn = 0.0 if rest else (np.sign(v) if abs(v) > 0.01 else np.sign(seg.wheel_end[j]))
        if rest:  # ZUPT at the segment's start too: the wheels are still all through it
            x, p, _, _ = update(x, p, [0, 1, 0, 0, 0], 0.0, lv.zupt_std_mps**2)
            ms[-1], ps[-1] = x, p
        still_lv = dataclasses.replace(lv, accel_mps2_per_rthz=0.0)  # at rest x stays put
        phi, q = _van_loan(seg.length_s[j], sgn, still_lv if rest else lv)
        bu = np.zeros(5)
        if not rest:
            bu[0], bu[1] = seg.sum_wu[j] / MASS, seg.sum_u[j] / MASS
        x = phi @ x + bu
        p = phi @ p @ phi.T + q
        if rest:
            x, p, _, _ = update(x, p, [0, 1, 0, 0, 0], 0.0, lv.zupt_std_mps**2)
        else:
            w = seg.wheel_end[j]  # V_w = V + lambda V_w
            d = w - x[1] - w * x[3]
            r = lv.wheel_speed_std_mps**2 + lv.slip_gain**2 * d * d
            x, p, _, _ = update(x, p, [0, 1, 0, w, 0], w, r)
        kind = seg.vo_kind[j + 1]
        if kind:  # VO late by d: the pose shows x(t_vo - d) = x - (d + back) V
            ahead = -model.vo_offset_s - seg.vo_back_s[j + 1]
            if kind == 1 and not framed:
                x[4] = x[0] + ahead * x[1] - seg.vo_z[j + 1]
            x, p, y, s = update(x, p, [1, ahead, 0, 0, -1], seg.vo_z[j + 1], lv.vo_std_m**2)
            nll += (np.log(s) + y * y / s) if kind == 2 or framed else 0.0
        x[2] = max(x[2], 0.0)
        ms.append(x)
        ps.append(p)
        rests.append(rest)
    return np.array(ms), np.array(ps), np.array(rests), nll


@pytest.mark.parametrize("clocked", [False, True])
@pytest.mark.parametrize("framed", [False, True])
@pytest.mark.parametrize("rest_from", [None, 40])
def test_filter_matches_textbook_kalman_filter(rest_from, framed, clocked):
    seg = _segments(rest_from=rest_from)
    model = dataclasses.replace(MODEL, frame0_m=0.01, frame0_std_m=0.003) if framed else MODEL
    if clocked:  # VO's stamps 40 ms late (kalman.py, the clocks)
        model = dataclasses.replace(model, vo_offset_s=0.04)
    fp = forward(seg, model, LEVELS)
    m, p, rest, nll = _textbook(seg, model, LEVELS)
    # Means to 2e-9 of their standard deviation (measured: 1.3e-9, V held at rest by the
    # ZUPT, where its sigma is 1e-3 m/s and sequential and matrix updates part at 1e-12).
    sigma = np.sqrt(np.einsum("kii->ki", p))
    np.testing.assert_allclose(fp.m_f / sigma, m / sigma, rtol=0, atol=2e-9)
    # Covariances to 1e-9 of their scale: of each sigma_a sigma_b (cancellation in the
    # update leaves 1e-15 absolute on entries made of terms 1e6 x larger).
    scale = np.sqrt(np.einsum("kii->ki", p))
    scale = scale[:, :, None] * scale[:, None, :]
    np.testing.assert_allclose(fp.p_f / scale, p / scale, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fp.rest, rest)
    assert fp.nll == pytest.approx(nll, rel=1e-9)


@pytest.mark.parametrize("ahead_s", [0.0, -0.04])
def test_smoother_equals_batch_least_squares(ahead_s):
    """On a linear-Gaussian problem (constant direction, no slip gain, F_dr never at 0) the
    RTS smoother is the posterior mean and covariance of all states given all data; also
    with VO's stamps late by d (compared with x - (d + back) V: kalman.py, the clocks)."""
    lv = dataclasses.replace(LEVELS, slip_gain=0.0)
    seg = _segments(n_seg=60, seed=3, first_vo=0)
    model = dataclasses.replace(MODEL, vo_offset_s=-ahead_s)
    fp = forward(seg, model, lv)
    assert (fp.sgn == 1).all() and (fp.m_f[:, 2] > 0).all()
    m_s, p_s = smooth(fp, model)
    # The joint Gaussian of all states and measurements, conditioned (no information form:
    # o has no process noise, so Q is singular).
    nb, nx = seg.bounds.size, 5
    mu = np.zeros((nb, nx))
    cov = np.zeros((nb * nx, nb * nx))
    o0 = MODEL.x0_m + (ahead_s - seg.vo_back_s[0]) * MODEL.v0_mps - seg.vo_z[0]  # first pose
    mu[0] = [MODEL.x0_m, MODEL.v0_mps, MODEL.fdr0_n, MODEL.slip0, o0]
    cov[:nx, :nx] = np.diag([1e-12, MODEL.v0_std_mps**2, MODEL.fdr0_std_n**2,
                             MODEL.slip0_std**2, kalman.VO_FRAME_STD_M**2])  # fmt: skip
    for j in range(nb - 1):
        phi, q = _van_loan(seg.length_s[j], 1.0, lv)
        mu[j + 1] = phi @ mu[j] + [seg.sum_wu[j] / MASS, seg.sum_u[j] / MASS, 0, 0, 0]
        a, b = slice(j * nx, j * nx + nx), slice(j * nx + nx, j * nx + 2 * nx)
        cov[b, : j * nx + nx] = phi @ cov[a, : j * nx + nx]
        cov[: j * nx + nx, b] = cov[b, : j * nx + nx].T
        cov[b, b] = phi @ cov[a, a] @ phi.T + q
    rows, ys, rs = [], [], []
    for j in range(nb):
        if j > 0:
            h = np.zeros(nb * nx)
            h[j * nx + 1], h[j * nx + 3] = 1.0, seg.wheel_end[j - 1]  # V_w = V + lambda V_w
            rows.append(h), ys.append(seg.wheel_end[j - 1]), rs.append(lv.wheel_speed_std_mps**2)
        if seg.vo_kind[j]:
            h = np.zeros(nb * nx)
            h[j * nx], h[j * nx + 1], h[j * nx + 4] = 1.0, ahead_s - seg.vo_back_s[j], -1.0
            rows.append(h), ys.append(seg.vo_z[j]), rs.append(lv.vo_std_m**2)
    hm = np.array(rows)
    gain = cov @ hm.T @ np.linalg.inv(hm @ cov @ hm.T + np.diag(rs))
    mean = mu.ravel() + gain @ (np.array(ys) - hm @ mu.ravel())
    post = cov - gain @ hm @ cov
    np.testing.assert_allclose(m_s.ravel(), mean, rtol=0, atol=1e-9)
    marg = np.array([post[j * nx : j * nx + 2, j * nx : j * nx + 2] for j in range(nb)])
    np.testing.assert_allclose(p_s[:, :2, :2], marg, rtol=1e-6, atol=1e-15)


def _rmse(est_x: np.ndarray, aligned: Aligned) -> float:
    truth = aligned.truth
    truth_x = np.interp(aligned.time_s, truth.time_s, truth.x_m)
    return float(np.sqrt(np.mean((est_x - truth_x) ** 2)))


def _compare(**sim) -> dict[str, float]:
    cols = simulated(**sim)
    robot = robot_with_fdr(0.8 * sim.get("fdr_n", 16.0))
    aligned = aligned_from(cols, robot)
    out = {}
    for method in (Method.KALMAN, Method.SMOOTHED):
        est = estimate(aligned, robot, method)
        out[method.value] = _rmse(est.x_m, aligned)
    vo = aligned.vo
    for track in vo_baselines(aligned.time_s, est.v_wo_mps, est.x_wo_m, vo.time_s,
                              vo.along_track_m(), None, robot.noise):  # fmt: skip
        out[track.name] = _rmse(track.x_m, aligned)
    return out


def test_kalman_and_smoothed_beat_the_baselines_on_slippery_ground():
    # paper run, alumina, F_dr_hat 20 % low; measured: kalman 8.4, smoothed 5.4,
    # best causal baseline (wheel_kf) 18.3, wheel_rts 9.5 mm.
    r = _compare(scenario="paper", seed=1, vo_rate_hz=1.0, vo_noise_m=0.01)
    best_causal = min(r[name] for name in CAUSAL)
    assert r["kalman"] < 0.55 * best_causal
    assert r["smoothed"] < 0.65 * r["wheel_rts"]


def test_force_model_pays_where_vo_is_sparse():
    # VO every 5 s (3 poses in the paper run: too few to fit levels, the guesses are used):
    # the wheel-speed filters cannot see the slip between poses. measured: kalman 33.0 mm,
    # best causal baseline (vo_reset) 67.1; smoothed 6.9, wheel_rts 160.
    r = _compare(scenario="paper", seed=102, vo_rate_hz=0.2, vo_noise_m=0.004, fdr_n=16.0)
    assert r["kalman"] < 0.65 * min(r[name] for name in CAUSAL)
    assert r["smoothed"] < 0.1 * r["wheel_rts"]


def test_zero_velocity_update_holds_the_robot_at_rest():
    cols = simulated(scenario="stop_and_go", seed=2, terrain="concrete", vo_rate_hz=1.0)
    robot = robot_with_fdr(12.8)
    aligned = aligned_from(cols, robot)
    est = estimate(aligned, robot, Method.KALMAN)
    truth_v = np.interp(aligned.time_s, aligned.truth.time_s, aligned.truth.v_mps)
    rest = ~est.moving
    assert rest.mean() > 0.1  # stop_and_go stands still between its cycles
    assert np.all(np.abs(truth_v[rest]) < 2e-3)  # ZUPT only where the robot is at rest
    assert np.max(np.abs(est.v_mps[rest])) < 2e-3
    assert np.all(est.fdr_n >= 0)


def test_locked_wheels_sliding_are_not_rest():
    """Wheels still, braking force below F_dr_hat, but V_hat = 0.4 m/s: the body slides, so
    no ZUPT; it decelerates by (u + F_dr)/M until it stops, then rests."""
    seg = _segments(n_seg=200, rest_from=0)
    seg = seg._replace(
        mean_u=np.full(200, -5.0),
        sum_u=np.full(200, -0.05),
        sum_wu=np.full(200, -5.0e-4),
        vo_kind=np.zeros(201, np.int64),
    )
    lv = dataclasses.replace(LEVELS, slip_gain=50.0, wheel_speed_std_mps=0.5)
    fp = forward(seg, MODEL, lv)
    sliding = np.abs(fp.m_f[:-1, 1]) > 0.01
    assert sliding[:10].all() and not fp.rest[:10].any()
    stop = int(np.argmax(~sliding))
    expected = 0.4 / ((5.0 + 15.0) / MASS)  # s to stop from 0.4 m/s at (u + F_dr)/M
    assert stop * 0.01 == pytest.approx(expected, rel=0.1)
    assert fp.rest[stop + 2 :].all()


def test_without_vo_kalman_is_wheel_fused_A():
    cols = simulated(scenario="paper", seed=4, vo_rate_hz=0.0, terrain="concrete")
    robot = robot_with_fdr(16.0)
    aligned = aligned_from(cols, robot)
    assert aligned.vo is None or aligned.vo.time_s.size < 2
    est = estimate(aligned, robot, Method.KALMAN)
    a = estimate(aligned, robot, Method.A)
    err, err_a, err_wo = (_rmse(x, aligned) for x in (est.x_m, a.x_m, a.x_wo_m))
    assert np.isfinite(est.x_m).all() and np.isfinite(est.x_std_m).all()
    assert err <= 1.05 * min(err_a, err_wo)
    assert est.update_time_s.size == 0


def test_vo_message_std_is_used_and_reported():
    cols = simulated(scenario="paper", seed=5, vo_rate_hz=1.0, vo_noise_m=0.005)
    robot = Robot()
    aligned = aligned_from(cols, robot)
    vo = aligned.vo
    with_std = dataclasses.replace(vo, std_m=np.full(vo.time_s.size, 0.0123))
    est = estimate(dataclasses.replace(aligned, vo=with_std), robot, Method.SMOOTHED)
    assert est.noise["vo_std_m"] == pytest.approx(0.0123)
    fixed = dataclasses.replace(robot, noise=NoiseSettings(vo_std_m=0.02, slip_gain=0.3))
    est = estimate(aligned, fixed, Method.KALMAN)
    assert est.noise["vo_std_m"] == 0.02 and est.noise["slip_gain"] == 0.3


def test_two_vo_poses_and_a_log_at_rest():
    t = np.arange(3000) * 1e-3
    zeros = np.zeros(t.size)
    vo = VoTrack(np.array([0.5, 2.5]), np.zeros(2), np.zeros(2), np.zeros(2))
    aligned = Aligned("rest", t, 1e-3, zeros, zeros, zeros, zeros, vo)
    for method in (Method.KALMAN, Method.SMOOTHED):
        est = estimate(aligned, Robot(), method)
        assert np.max(np.abs(est.x_m)) < 1e-6 and np.max(np.abs(est.v_mps)) < 1e-6
        assert not est.moving.any()


@pytest.mark.parametrize(
    "value, message",
    [
        ("often", r"noise.slip_gain: expected a number or 'auto', got 'often'"),
        (-1.0, r"noise.slip_gain: must be >= 0, got -1"),
        (True, r"noise.slip_gain: expected a number, got bool"),
    ],
)
def test_noise_keys_reject_bad_values(value, message):
    with pytest.raises(ConfigError, match=message):
        robot_from_mapping({"noise": {"slip_gain": value}}, "r.yaml", {})


def test_noise_keys_take_auto_or_numbers():
    robot = robot_from_mapping({"noise": {"vo_std_m": 0.01, "accel_mps2_per_rthz": "auto"}},
                               "r.yaml", {})  # fmt: skip
    assert robot.noise.vo_std_m == 0.01 and robot.noise.accel_mps2_per_rthz == "auto"
    with pytest.raises(ConfigError, match=r"noise.vo_std_m: must be > 0, got 0"):
        robot_from_mapping({"noise": {"vo_std_m": 0}}, "r.yaml", {})
