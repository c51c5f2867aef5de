"""A planar plant for simulated logs with turns: two driven wheels, body speed and yaw.

The straight plant (sim.plant, eqs. (1)-(5)) with a yaw degree of freedom: each wheel runs
eq. (1) on its own contact point, whose ground speed is V -+ Omega W/2 (left, right), so each
wheel has its own slip ratio, eq. (4), on the terrain's slip curve. The body is

    M V'       = F_l + F_r - (F_dr + c_turn |Omega|) sgn V     (turning resistance, skid-steer)
    I_z Omega' = (F_r - F_l) W/2 - M_skid sgn Omega           (lateral skidding of the wheels)

A skid-steer robot's lateral skidding both resists yaw (M_skid) and costs longitudinal force
(c_turn); together with the slip they make the yaw rate smaller than the wheels' speed
difference over W (an effective track width chi W, chi > 1). Integrated by linearly implicit
Euler with a finite-difference Jacobian at the plant's sub-step; the PI speed control,
encoders, VO poses (now with x, y and yaw noise) and terrains are sim.plant's. A gyro
(`imu_wz`) reads the yaw rate plus a constant bias and white noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.sim.plant import GRAVITY_MPS2, SimConfig, _vo


@dataclass(frozen=True)
class PlanarScenario:
    """Body speed and yaw rate references, piecewise linear, for the wheels' PI control."""

    name: str
    description: str
    duration_s: float
    knots: tuple[tuple[float, float, float], ...]  # (time s, speed m/s, yaw rate rad/s)
    skid: bool = False  # skid-steer: lateral skid moment and turning resistance

    def refs(self) -> tuple[Callable, Callable]:
        """(speed reference [m/s], yaw rate reference [rad/s]) as functions of time [s]."""
        k = np.array(self.knots)
        return (lambda t: np.interp(t, k[:, 0], k[:, 1]), lambda t: np.interp(t, k[:, 0], k[:, 2]))

    def speed_ref(self) -> Callable[[np.ndarray], np.ndarray]:
        """The speed reference [m/s] as a function of time [s]."""
        return self.refs()[0]


@dataclass(frozen=True)
class Body:
    """What the straight plant does not have: yaw inertia, track width and skidding."""

    track_width_m: float = 0.4
    yaw_inertia_kgm2: float = 1.05  # 30.6 kg over a 0.5 m x 0.4 m footprint
    skid_moment_nm: float = 0.0  # M_skid (0: differential drive on a caster)
    turning_resistance_ns_per_rad: float = 0.0  # c_turn
    gyro_bias_rad_s: float = 0.004
    gyro_noise_rad_s: float = 0.002  # per sample (1 kHz: 6e-5 rad/sqrt(s))


DIFF_DRIVE = Body()
SKID_STEER = Body(skid_moment_nm=2.0, turning_resistance_ns_per_rad=10.0)


def _figure8(seed: int) -> PlanarScenario:
    radius = 0.8 + 0.1 * (seed % 3)
    speed = 0.2
    rate = speed / radius
    lap = 2 * math.pi / rate
    t0, ramp = 1.0, 1.0
    knots = [(0.0, 0.0, 0.0), (t0, 0.0, 0.0), (t0 + ramp, speed, rate)]
    t = t0 + ramp + lap - ramp
    knots += [(t, speed, rate), (t + 0.5, speed, -rate), (t + 0.5 + lap, speed, -rate)]
    t += 0.5 + lap
    knots += [(t + 1.0, 0.0, 0.0), (t + 3.0, 0.0, 0.0)]
    return PlanarScenario("figure8", "two circles, left then right, 0.2 m/s", t + 3.0, tuple(knots))


def _polygon(name: str, description: str, side_m: float, skid: bool) -> PlanarScenario:
    speed, rate = 0.2, 0.4
    turn = (math.pi / 2) / rate
    knots = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
    t = 1.0
    for _ in range(4):
        drive = side_m / speed
        knots += [(t + 0.5, speed, 0.0), (t + drive, speed, 0.0), (t + drive + 0.5, 0.0, 0.0)]
        t += drive + 0.5
        knots += [(t + 0.2, 0.0, rate), (t + turn, 0.0, rate), (t + turn + 0.2, 0.0, 0.0)]
        t += turn + 0.2
    knots += [(t + 1.0, 0.0, 0.0)]
    return PlanarScenario(name, description, t + 1.0, tuple(knots), skid)


def _skid_turns(seed: int) -> PlanarScenario:
    rng = np.random.default_rng(seed + 2000)
    knots = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0)]
    t = 1.0
    while t < 50.0:
        speed = float(rng.choice([0.0, 0.1, 0.15, 0.2]))
        rate = float(rng.choice([-0.4, -0.2, 0.0, 0.2, 0.4]))
        hold = float(rng.uniform(3.0, 7.0))
        knots += [(t + 0.8, speed, rate), (t + 0.8 + hold, speed, rate)]
        t += 0.8 + hold
    knots += [(t + 1.0, 0.0, 0.0), (t + 3.0, 0.0, 0.0)]
    return PlanarScenario(
        "skid_turns", "skid-steer: arcs and turns in place", t + 3.0, tuple(knots), skid=True
    )


def planar_scenario(name: str, seed: int = 0) -> PlanarScenario:
    """The planar scenario `name` (figure8, square, skid_turns); `seed` varies the random ones."""
    if name == "figure8":
        return _figure8(seed)
    if name == "square":
        return _polygon("square", "2 m square, turns in place, differential drive", 2.0, False)
    if name == "skid_turns":
        return _skid_turns(seed)
    raise ValueError(name)


@compiled
def _rhs(st, tq, p, fdr_k, normal, slips):
    """d/dt of (w_l, w_r, V, Omega); the slip ratios of eq. (4) per wheel into `slips`.
    p: J, B, T_fr, c, M, I_z, W, M_skid, c_turn, mu_max, lambda_c, eps, q (F_dr per |V|)."""
    big_j, big_b, t_fr, c, m, iz, width, m_skid, c_turn, mu_max, lam_c, eps, q = p
    f = np.zeros(4)
    force = np.zeros(2)
    half = 0.5 * width
    for i in range(2):
        vg = st[2] + (2 * i - 1) * half * st[3]  # the contact point's ground speed
        vw = c * st[i]
        den = max(abs(vw), abs(vg), eps)
        force[i] = normal * mu_max * math.tanh((vw - vg) / den / lam_c)
        sg = 1.0 if vg > 0 else (-1.0 if vg < 0 else (1.0 if vw >= 0 else -1.0))
        slips[i] = sg * (vw - vg) / den
        f[i] = (tq[i] - c * force[i] - big_b * st[i] - t_fr * math.tanh(st[i] / 0.5)) / big_j
    resist = fdr_k + q * abs(st[2]) + c_turn * abs(st[3])
    f[2] = (force[0] + force[1] - resist * math.tanh(st[2] / 2e-4)) / m
    f[3] = ((force[1] - force[0]) * half - m_skid * math.tanh(st[3] / 1e-3)) / iz
    return f


@compiled
def _run(p, torque_limit, kp, ki, omega_ref, fdr_base, normal, log_dt, substeps):
    """The plant loop; per sample: torques, angles, x, y, yaw, V, Omega, slips, F_dr."""
    n = omega_ref.shape[0]
    out = np.zeros((n, 12))
    s = np.zeros(4)  # w_l, w_r, V, Omega
    theta = np.zeros(2)
    integ = np.zeros(2)
    x = y = yaw = 0.0
    slips = np.zeros(2)
    scratch = np.zeros(2)
    h = log_dt / substeps
    tq = np.zeros(2)
    jac = np.zeros((4, 4))
    eye = np.eye(4)
    for k in range(n):
        for i in range(2):
            err = omega_ref[k, i] - s[i]
            u = kp * err + ki * integ[i]
            if -torque_limit < u < torque_limit:
                integ[i] += err * log_dt
            tq[i] = min(torque_limit, max(-torque_limit, u))
        fx = _rhs(s, tq, p, fdr_base[k], normal, slips)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = tq[0], tq[1], theta[0], theta[1]
        out[k, 4], out[k, 5], out[k, 6], out[k, 7], out[k, 8] = x, y, yaw, s[2], s[3]
        out[k, 9], out[k, 10] = slips[0], slips[1]
        out[k, 11] = fdr_base[k] + p[12] * abs(s[2]) + p[8] * abs(s[3])
        for sub in range(substeps):
            if sub > 0:
                fx = _rhs(s, tq, p, fdr_base[k], normal, scratch)
            for col in range(4):
                st = s.copy()
                dlt = 1e-7 * max(1.0, abs(st[col]))
                st[col] += dlt
                jac[:, col] = (_rhs(st, tq, p, fdr_base[k], normal, scratch) - fx) / dlt
            ds = np.linalg.solve(eye - h * jac, h * fx)
            for i in range(2):
                theta[i] += h * (s[i] + 0.5 * ds[i])
            v_mid = s[2] + 0.5 * ds[2]
            yaw_mid = yaw + 0.5 * h * (s[3] + 0.25 * ds[3])
            x += h * v_mid * math.cos(yaw_mid)
            y += h * v_mid * math.sin(yaw_mid)
            yaw += h * (s[3] + 0.5 * ds[3])
            s += ds
    return out


def simulate_planar(cfg: SimConfig, sc: PlanarScenario, body: Body | None = None) -> dict:
    """Run the planar plant on the scenario `sc`; log columns (canonical names) with truth.

    `cfg` gives the plant, terrain, F_dr, VO and encoder settings as for the straight plant
    (its speed reference is not used: the scenario's speed and yaw rate are); `body` the
    yaw inertia, track width and skidding (None: SKID_STEER for a skid scenario, else
    DIFF_DRIVE).
    """
    body = body or (SKID_STEER if sc.skid else DIFF_DRIVE)
    pl, terr = cfg.plant, cfg.terrain
    rng = np.random.default_rng(cfg.seed)
    n = int(round(sc.duration_s / cfg.log_dt_s)) + 1
    t = np.arange(n) * cfg.log_dt_s
    c = pl.r_over_g_m
    j_eff = pl.inertia_kgm2 + 0.5 * pl.mass_kg * c * c
    kp, ki = 2 * cfg.pole_rad_s * j_eff, cfg.pole_rad_s**2 * j_eff
    speed_ref, rate_ref = sc.refs()
    # Wheel references from the kinematics the robot believes (its track width, chi = 1).
    half = 0.5 * body.track_width_m
    omega_ref = np.stack([speed_ref(t) - half * rate_ref(t), speed_ref(t) + half * rate_ref(t)], 1)
    omega_ref /= c
    fdr_base = cfg.fdr_mean_n + cfg.fdr_amplitude_n * np.sin(2 * np.pi * t / cfg.fdr_period_s)
    normal = pl.mass_kg * GRAVITY_MPS2 * cfg.load_share / 2.0
    p = np.array(
        [
            pl.inertia_kgm2,
            pl.viscous_nms_per_rad,
            pl.coulomb_nm,
            c,
            pl.mass_kg,
            body.yaw_inertia_kgm2,
            body.track_width_m,
            body.skid_moment_nm,
            body.turning_resistance_ns_per_rad,
            terr.mu_max,
            terr.lambda_c,
            cfg.epsilon_mps,
            cfg.fdr_speed_coeff_ns_per_m,
        ]
    )
    o = _run(
        p, cfg.torque_limit_nm, kp, ki, omega_ref, fdr_base, normal, cfg.log_dt_s, cfg.substeps
    )
    quantum = 2 * np.pi / 2**cfg.encoder_bits
    out = {
        "t": t,
        "torque_l": o[:, 0],
        "torque_r": o[:, 1],
        "enc_l": np.floor(o[:, 2] / quantum) * quantum,
        "enc_r": np.floor(o[:, 3] / quantum) * quantum,
    }
    out.update(_vo(t, o[:, 4], cfg, rng, o[:, 5], o[:, 6]))
    gyro = o[:, 8] + body.gyro_bias_rad_s + body.gyro_noise_rad_s * rng.standard_normal(n)
    truth = {"gt_x": 4, "gt_y": 5, "gt_yaw": 6, "gt_v": 7, "gt_slip_l": 9, "gt_slip_r": 10}
    out.update({k: o[:, col] for k, col in truth.items()})
    out["gt_fdr"] = o[:, 11]
    out["imu_wz"] = gyro
    decimals = {"t": 6, "torque_l": 6, "torque_r": 6, "enc_l": 9, "enc_r": 9, "gt_yaw": 9}
    decimals.update(vo_x=5, vo_y=5, vo_yaw=5, imu_wz=7)
    return {k: np.round(v, decimals.get(k, 6)) for k, v in out.items()}
