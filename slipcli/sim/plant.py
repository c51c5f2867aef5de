"""The paper's plant, eqs. (1)-(5), for simulated logs with known truth.

Two driven wheels (motor side: J w' = T - (r/G) F_x - B w - T_fr sgn w), one body
(M V' = sum F_x - F_dr sgn V), F_x = mu(lambda) N with lambda from eq. (4). Integrated by
linearly implicit Euler at a sub-step finer than the log rate (the wheel-ground coupling is
stiff at low speed); sign functions are smoothed over +-0.5 rad/s (wheel) and +-0.2 mm/s (body).
Per-wheel PI speed control (both closed-loop poles at -pole_rad_s with no slip, Sec. V)
with torque limits runs at the log rate; encoders are quantised; VO poses come at a set
rate with noise and dropouts.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slipcli.robot import Plant

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class Terrain:
    """mu(lambda) = mu_max tanh(lambda / lambda_c): a smooth, saturating slip curve."""

    name: str
    mu_max: float
    lambda_c: float


TERRAINS = {
    # Loose alumina balls: low peak traction reached only at large slip (the paper's test bed).
    "alumina": Terrain("alumina", 0.15, 0.2),
    # Firm ground: traction builds within a few percent of slip (nearly no slip).
    "concrete": Terrain("concrete", 0.8, 0.02),
}


@dataclass(frozen=True)
class SimConfig:
    plant: Plant
    terrain: Terrain
    speed_ref_mps: Callable[[np.ndarray], np.ndarray]  # wheel speed reference V_w(t)
    duration_s: float
    fdr_mean_n: float
    fdr_amplitude_n: float = 0.0  # sinusoidal variation of F_dr around its mean
    fdr_period_s: float = 7.0
    fdr_speed_coeff_ns_per_m: float = 0.0  # F_dr = mean + coeff |V| (speed-dependent part)
    log_dt_s: float = 1e-3
    substeps: int = 4
    load_share: float = 2.0 / 3.0  # share of the weight on the two driven wheels
    pole_rad_s: float = 10.0
    torque_limit_nm: float = 0.3
    encoder_bits: int = 14
    vo_rate_hz: float = 1.0
    vo_noise_m: float = 0.003
    vo_dropout: float = 0.0
    epsilon_mps: float = 0.01
    seed: int = 0
    imu_rate_hz: float = 0.0  # forward accelerometer `imu_ax` at this rate (0: none)
    imu_noise_mps2: float = 0.0  # its white noise, 1-sigma per reading [m/s^2]
    imu_bias_mps2: float = 0.0  # its constant bias [m/s^2]


PROGRESS_EVERY = 5000  # samples between progress calls


def simulate(
    cfg: SimConfig, progress: Callable[[int, int], None] | None = None
) -> dict[str, np.ndarray]:
    """Run the plant configured by `cfg`; returns log columns (canonical names) including
    truth columns.

    `progress(done, total)`, if given, is called every PROGRESS_EVERY samples and at the end.
    """
    p, terr = cfg.plant, cfg.terrain
    rng = np.random.default_rng(cfg.seed)
    n = int(round(cfg.duration_s / cfg.log_dt_s)) + 1
    t = np.arange(n) * cfg.log_dt_s
    c = p.r_over_g_m
    big_j, big_b, t_fr, m = p.inertia_kgm2, p.viscous_nms_per_rad, p.coulomb_nm, p.mass_kg
    normal = m * GRAVITY_MPS2 * cfg.load_share / 2.0
    mu_max, lam_c, eps = terr.mu_max, terr.lambda_c, cfg.epsilon_mps
    w0, v0 = 0.5, 2e-4
    j_eff = big_j + 0.5 * m * c * c
    kp, ki = 2 * cfg.pole_rad_s * j_eff, cfg.pole_rad_s**2 * j_eff
    omega_ref = cfg.speed_ref_mps(t) / c
    fdr_base = cfg.fdr_mean_n + cfg.fdr_amplitude_n * np.sin(2 * np.pi * t / cfg.fdr_period_s)
    h = cfg.log_dt_s / cfg.substeps
    t_max = cfg.torque_limit_nm

    cols = {
        k: np.zeros(n)
        for k in (
            "torque_l",
            "torque_r",
            "theta_l",
            "theta_r",
            "gt_x",
            "gt_v",
            "gt_slip_l",
            "gt_slip_r",
            "gt_fdr",
        )
    }
    w = [0.0, 0.0]
    theta = [0.0, 0.0]
    integ = [0.0, 0.0]
    v = x = 0.0
    slips = [0.0, 0.0]
    tanh = math.tanh
    for k in range(n):
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k, n)
        fdr_k = fdr_base[k] + cfg.fdr_speed_coeff_ns_per_m * abs(v)
        cols["gt_x"][k], cols["gt_v"][k], cols["gt_fdr"][k] = x, v, fdr_k
        cols["theta_l"][k], cols["theta_r"][k] = theta
        cols["gt_slip_l"][k], cols["gt_slip_r"][k] = slips
        torques = []
        for i in (0, 1):
            err = omega_ref[k] - w[i]
            u = kp * err + ki * integ[i]
            if -t_max < u < t_max:
                integ[i] += err * cfg.log_dt_s
            torques.append(min(t_max, max(-t_max, u)))
        cols["torque_l"][k], cols["torque_r"][k] = torques
        for _ in range(cfg.substeps):
            f, a, b, kk = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
            force = [0.0, 0.0]
            for i in (0, 1):
                vw = c * w[i]
                den = max(abs(vw), abs(v), eps)
                sgn = 1.0 if v > 0 else (-1.0 if v < 0 else (1.0 if vw >= 0 else -1.0))
                lam = sgn * (vw - v) / den
                slips[i] = lam
                th = tanh(lam / lam_c)
                force[i] = sgn * normal * mu_max * th
                kk[i] = normal * mu_max / lam_c * (1.0 - th * th) / den
                tw = tanh(w[i] / w0)
                f[i] = (torques[i] - c * force[i] - big_b * w[i] - t_fr * tw) / big_j
                a[i] = (c * c * kk[i] + big_b + t_fr / w0 * (1.0 - tw * tw)) / big_j
                b[i] = c * kk[i] / big_j
            fdr_k = fdr_base[k] + cfg.fdr_speed_coeff_ns_per_m * abs(v)
            tv = tanh(v / v0)
            f_v = (force[0] + force[1] - fdr_k * tv) / m
            d = (kk[0] + kk[1] + fdr_k / v0 * (1.0 - tv * tv)) / m
            lhs, rhs = 1.0 + h * d, h * f_v
            for i in (0, 1):
                g = h * c * kk[i] / m / (1.0 + h * a[i])
                lhs -= g * h * b[i]
                rhs += g * h * f[i]
            dv = rhs / lhs
            for i in (0, 1):
                dw = (h * f[i] + h * b[i] * dv) / (1.0 + h * a[i])
                theta[i] += h * (w[i] + 0.5 * dw)
                w[i] += dw
            x += h * (v + 0.5 * dv)
            v += dv
    if progress is not None:
        progress(n, n)
    quantum = 2 * np.pi / 2**cfg.encoder_bits
    out = {
        "t": t,
        "torque_l": cols["torque_l"],
        "torque_r": cols["torque_r"],
        "enc_l": np.floor(cols["theta_l"] / quantum) * quantum,
        "enc_r": np.floor(cols["theta_r"] / quantum) * quantum,
    }
    out.update(_vo(t, cols["gt_x"], cfg, rng))
    for key in ("gt_x", "gt_v", "gt_slip_l", "gt_slip_r", "gt_fdr"):
        out[key] = cols[key]
    if cfg.imu_rate_hz > 0:
        out["imu_ax"] = _accelerometer(t, cols["gt_v"], cfg, rng)
    # Written with the precision a logger would use: 1 us, 1 uN m, 1 nrad, 10 um, 1e-6.
    decimals = {
        "t": 6,
        "torque_l": 6,
        "torque_r": 6,
        "enc_l": 9,
        "enc_r": 9,
        "vo_x": 5,
        "vo_y": 5,
        "vo_yaw": 5,
        "imu_ax": 5,
    }
    return {k: np.round(v, decimals.get(k, 6)) for k, v in out.items()}


def _accelerometer(
    t: np.ndarray, v: np.ndarray, cfg: SimConfig, rng: np.random.Generator
) -> np.ndarray:
    """Forward specific force on level ground, as an IMU that averages over its period: the
    true speed `v`'s change over each 1/cfg.imu_rate_hz s (at times `t`, a reading at the
    period's end), plus cfg.imu_bias_mps2 and white noise of cfg.imu_noise_mps2; NaN on the
    rows between readings."""
    out = np.full(t.size, np.nan)
    every = max(1, int(round(1.0 / (cfg.imu_rate_hz * cfg.log_dt_s))))
    rows = np.arange(every, t.size, every)
    accel = (v[rows] - v[rows - every]) / (t[rows] - t[rows - every])
    out[rows] = accel + cfg.imu_bias_mps2 + cfg.imu_noise_mps2 * rng.standard_normal(rows.size)
    return out


def _vo(
    t: np.ndarray,
    x: np.ndarray,
    cfg: SimConfig,
    rng: np.random.Generator,
    y: np.ndarray | None = None,
    yaw: np.ndarray | None = None,
) -> dict:
    """VO poses every 1/rate s (the first at t = 0, never dropped), NaN elsewhere.

    `y`, `yaw`: the true planar pose (sim.planar); the straight plant's are 0.
    """
    n = t.size
    vo_x, vo_y, vo_yaw = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    if cfg.vo_rate_hz > 0:
        step = int(round(1.0 / (cfg.vo_rate_hz * cfg.log_dt_s)))
        rows = np.arange(0, n, step)
        kept = rows[(rng.random(rows.size) >= cfg.vo_dropout) | (rows == 0)]
        noise = cfg.vo_noise_m
        vo_x[kept] = x[kept] + noise * rng.standard_normal(kept.size)
        vo_y[kept] = noise * rng.standard_normal(kept.size)
        vo_yaw[kept] = 0.002 * rng.standard_normal(kept.size)
        if y is not None and yaw is not None:
            vo_y[kept] += y[kept]
            vo_yaw[kept] += yaw[kept]
        # VO's frame is its first keyframe: that pose is exact by definition.
        vo_x[0], vo_y[0], vo_yaw[0] = x[0], 0.0, 0.0
        if y is not None and yaw is not None:
            vo_y[0], vo_yaw[0] = y[0], yaw[0]
    return {"vo_x": vo_x, "vo_y": vo_y, "vo_yaw": vo_yaw}
