"""Driving force observer (paper Fig. 4), from eq. (1).

Symbols: T motor torque, omega motor speed, J, B, T_fr of Table I (motor side), r/G.

    F_x_hat = (G/r) * (LPF[T] - J d/dt LPF[omega] - B LPF[omega] - T_fr sgn(LPF[omega]))

One first-order low-pass of time constant tau on every input, so all terms share a phase;
LPF[omega] is the pseudo-derivative s/(tau s + 1) of the encoder angle, and by the Tustin
identity (filters.py) d/dt LPF[omega] = (omega_raw - LPF[omega]) / tau, with omega_raw the
backward difference of the angle (the first sample repeating the second).

At standstill sgn(omega) is undefined: the Coulomb term is then static friction of unknown
size up to T_fr. While the wheel is still (|V_w| <= still_mps) the observer takes the
smallest force consistent with the data: static friction absorbs up to T_fr of the torque.

Real friction is not T_fr sgn(omega) at creep speeds either: below a transition speed
(Stribeck; the simulator's T_fr tanh(omega / 0.5 rad/s)) it is partial, of a size the
model does not know. Subtracting the full T_fr from a wheel creeping at 0.1-2 mm/s after a
stop makes a phantom force of T_fr G/r per wheel (-28 N for the paper's robot, issue 12
cause 5). So in the creep band still_mps < |V_w| <= creep_mps (creep_mps = (r/G)
plant.coulomb_creep_rad_s, 2.4 mm/s for the paper's robot, where the simulator's friction
has reached 99.5 % of T_fr) the observer takes the smallest friction consistent with the
data again, now knowing its sign: friction opposes the turning, so it is the value in
[0, T_fr] sgn(omega) nearest the residual torque (F_x_hat = 0 for a creeping wheel whose
residual lies in that range). Above the band, and whenever the residual exceeds T_fr in
the direction of turning, this is the paper's eq. (1). `still_mps` alone is what the rest
rules of the integrators use ("the wheels turn"); plant.coulomb_creep_rad_s = 0 gives the
paper's full T_fr sgn(omega) down to the still threshold.

The still threshold `still_speed_mps` is the speed resolution of LPF[omega]: one encoder
quantum q per filter time constant, (r/G) q / tau. A single count in one sample raises
LPF[omega] to at most 4 tau q / (2 tau + T_2)^2 < q / tau, so quantisation jitter of a
wheel at rest never counts as turning, while any steady turning of a count per tau does.
q is 2 pi / counts_per_rev (times G for a wheel-side encoder) when the log gives counts,
else the smallest angle step the log shows above QUANTUM_FLOOR_RAD (rounding of logged
floats lies below it). The paper's 14-bit encoder gives 0.06 mm/s.

`driving_force` is the production path (a compiled loop, numba); `driving_force_reference`
is the literal per-sample loop in Python, for tests and `estimate(..., reference=True)`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from slipcli.estimation.compiled import compiled
from slipcli.estimation.filters import tustin_lowpass
from slipcli.robot import Plant

# Angle steps below this (motor rad) are taken as rounding of the logged floats, not counts.
QUANTUM_FLOOR_RAD = 1e-6


def encoder_quantum_rad(angles_rad: tuple[np.ndarray, ...], counts_quantum_rad: float) -> float:
    """The encoder's motor-side resolution: `counts_quantum_rad` when the log gave counts
    (> 0), else the smallest step above QUANTUM_FLOOR_RAD in any of `angles_rad` (the
    wheels' motor-side angles).
    """
    if counts_quantum_rad > 0:
        return float(counts_quantum_rad)
    smallest = np.inf
    for angle in angles_rad:
        smallest = min(smallest, _smallest_step(np.ascontiguousarray(angle, dtype=float),
                                                QUANTUM_FLOOR_RAD))  # fmt: skip
    return QUANTUM_FLOOR_RAD if not np.isfinite(smallest) else smallest


@compiled
def _smallest_step(angle, floor):
    """The smallest |angle[k+1] - angle[k]| above `floor` (inf if none), in one pass."""
    smallest = np.inf
    for k in range(angle.shape[0] - 1):
        step = abs(angle[k + 1] - angle[k])
        if floor < step < smallest:
            smallest = step
    return smallest


def still_speed_mps(quantum_rad: float, tau_s: float, r_over_g_m: float) -> float:
    """Wheel surface speed at or below which a wheel counts as not turning: (r/G) q / tau,
    with q = quantum_rad (one encoder count, motor side), tau = tau_s (the observer's filter
    time constant) and r/G = r_over_g_m.
    """
    return r_over_g_m * quantum_rad / tau_s


@dataclass(frozen=True)
class WheelSignals:
    """Observer outputs for one wheel, on the estimator's time base."""

    wheel_speed_mps: np.ndarray  # V_w = (r/G) LPF[omega], eq. (3)
    force_n: np.ndarray  # F_x_hat, eq. (1) solved for F_x
    r_over_g_m: float
    # The lambda form of the reference integrator needs these; the production path has none.
    omega_rad_s: np.ndarray | None = None  # LPF[omega], motor side
    omega_dot_rad_s2: np.ndarray | None = None  # d/dt LPF[omega]
    still_mps: float = 0.0  # |V_w| at or below this: not turning (`still_speed_mps`)
    creep_mps: float = 0.0  # |V_w| at or below this: friction not fully developed


def driving_force(
    torque_nm: np.ndarray,
    angle_rad: np.ndarray,
    dt_s: float,
    tau_s: float,
    plant: Plant,
    still_mps: float,
    creep_mps: float = 0.0,
) -> WheelSignals:
    """Estimate one wheel's driving force F_x from its motor torque and encoder angle.

    The residual torque LPF[T] - J omega_dot - B omega is computed as
    LPF[T] + (J/tau - B) omega - (J/tau) omega_raw (the Tustin identity above).

    torque_nm, angle_rad: motor-side torque and angle on the time base of step dt_s; tau_s:
    the filters' time constant; plant: J, B, T_fr and r/G (Table I); still_mps: the still
    threshold (`still_speed_mps`); creep_mps: the top of the creep band (0: no band).
    """
    n = angle_rad.size
    speed_out, force_out = np.empty(n), np.empty(n)
    alpha, beta = tustin_lowpass(dt_s, tau_s)
    params = ObserverParams(  # floats, not ints from a robot file: one compiled signature
        dt_s=float(dt_s),
        tau_s=float(tau_s),
        alpha=float(alpha),
        beta=float(beta),
        inertia_kgm2=float(plant.inertia_kgm2),
        viscous_nms_per_rad=float(plant.viscous_nms_per_rad),
        coulomb_nm=float(plant.coulomb_nm),
        still_rad_s=float(still_mps / plant.r_over_g_m),
        creep_rad_s=float(max(still_mps, creep_mps) / plant.r_over_g_m),
        r_over_g_m=float(plant.r_over_g_m),
    )
    torque = np.ascontiguousarray(torque_nm, dtype=float)
    _observe(torque, np.ascontiguousarray(angle_rad, dtype=float), params, speed_out, force_out)
    return WheelSignals(
        speed_out, force_out, plant.r_over_g_m, still_mps=still_mps, creep_mps=creep_mps
    )


class ObserverParams(NamedTuple):
    """The observer kernel's scalars, by name (a numba-typed record)."""

    dt_s: float  # T_2
    tau_s: float  # the low-pass time constant
    alpha: float  # Tustin low-pass: y[k] = alpha y[k-1] + beta (u[k] + u[k-1])
    beta: float
    inertia_kgm2: float  # J (motor side)
    viscous_nms_per_rad: float  # B
    coulomb_nm: float  # T_fr
    still_rad_s: float  # |LPF[omega]| at or below it: the wheel is still
    creep_rad_s: float  # ... at or below it: in the creep band (partial friction)
    r_over_g_m: float  # r / G


@compiled
def _observe(torque, angle, p, speed_out, force_out):
    """The loop of `driving_force` (ObserverParams `p`): both filters, eq. (1)'s residual
    and the friction per sample."""
    n, dt, rate, coulomb = angle.size, p.dt_s, 1.0 / p.tau_s, p.coulomb_nm
    raw_prev = (angle[1] - angle[0]) / dt if n > 1 else 0.0  # omega_raw[0] repeats [1]
    omega, torque_f, torque_prev = raw_prev, torque[0], torque[0]
    for k in range(n):
        raw = (angle[k] - angle[k - 1]) / dt if k else raw_prev  # omega_raw, backward difference
        omega = p.alpha * omega + p.beta * (raw + raw_prev)  # LPF[omega_raw]
        torque_f = p.alpha * torque_f + p.beta * (torque[k] + torque_prev)  # LPF[T]
        omega_dot = (raw - omega) * rate  # d/dt LPF[omega] = (omega_raw - LPF[omega]) / tau
        # eq. (1): LPF[T] - J d/dt LPF[omega] - B LPF[omega], before the Coulomb term
        residual = torque_f - p.inertia_kgm2 * omega_dot - p.viscous_nms_per_rad * omega
        if abs(omega) <= p.still_rad_s:  # still: static friction up to T_fr absorbs torque
            friction = min(max(residual, -coulomb), coulomb)
        elif abs(omega) <= p.creep_rad_s:  # creep band: partial friction, against the turning
            friction = (
                min(max(residual, 0.0), coulomb) if omega > 0 else max(min(residual, 0.0), -coulomb)
            )
        else:
            friction = coulomb if omega > 0 else -coulomb  # T_fr sgn(LPF[omega])
        speed_out[k] = p.r_over_g_m * omega  # V_w, eq. (3)
        force_out[k] = (residual - friction) / p.r_over_g_m  # F_x_hat = (G/r)(... - T_fr sgn)
        raw_prev, torque_prev = raw, torque[k]


def driving_force_reference(
    torque_nm: np.ndarray,
    angle_rad: np.ndarray,
    dt_s: float,
    tau_s: float,
    plant: Plant,
    still_mps: float,
    creep_mps: float = 0.0,
) -> WheelSignals:
    """Literal per-sample loop of Fig. 4 (slow; for tests and the reference estimate).

    Parameters as `driving_force`: torque_nm, angle_rad motor side on steps of dt_s, tau_s,
    plant, still_mps and creep_mps.
    """
    n = angle_rad.size
    # 1 / (tau s + 1) by the trapezoid rule: y[k] = alpha y[k-1] + beta (u[k] + u[k-1])
    alpha, beta = (2 * tau_s - dt_s) / (2 * tau_s + dt_s), dt_s / (2 * tau_s + dt_s)
    omega, omega_dot, force = np.zeros(n), np.zeros(n), np.zeros(n)
    raw_prev = (angle_rad[1] - angle_rad[0]) / dt_s if n > 1 else 0.0
    w, lt, torque_prev = raw_prev, float(torque_nm[0]), float(torque_nm[0])
    for k in range(n):
        raw = (angle_rad[k] - angle_rad[k - 1]) / dt_s if k else raw_prev
        w = alpha * w + beta * (raw + raw_prev)  # LPF[omega_raw]
        lt = alpha * lt + beta * (torque_nm[k] + torque_prev)  # LPF[T]
        w_dot = (raw - w) / tau_s
        residual = lt - plant.inertia_kgm2 * w_dot - plant.viscous_nms_per_rad * w
        if abs(w) <= still_mps / plant.r_over_g_m:
            friction = min(max(residual, -plant.coulomb_nm), plant.coulomb_nm)
        elif abs(w) <= max(still_mps, creep_mps) / plant.r_over_g_m:
            # the friction of a turning wheel opposes the turning, of unknown size <= T_fr
            low, high = (0.0, plant.coulomb_nm) if w > 0 else (-plant.coulomb_nm, 0.0)
            friction = min(max(residual, low), high)
        else:
            friction = plant.coulomb_nm * (1.0 if w > 0 else -1.0)
        omega[k], omega_dot[k] = w, w_dot
        force[k] = (residual - friction) / plant.r_over_g_m
        raw_prev, torque_prev = raw, float(torque_nm[k])
    return WheelSignals(
        plant.r_over_g_m * omega, force, plant.r_over_g_m, omega, omega_dot, still_mps, creep_mps
    )
