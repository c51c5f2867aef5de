"""Driving force observer (paper Fig. 4), from eq. (1).

Symbols: T motor torque, omega motor speed, J, B, T_fr of Table I (motor side), r/G.

    F_x_hat = (G/r) * (LPF[T] - J d/dt LPF[omega] - B LPF[omega] - T_fr sgn(LPF[omega]))

One first-order low-pass of time constant tau on every input, so all terms share a phase;
LPF[omega] is the pseudo-derivative s/(tau s + 1) of the encoder angle.

At standstill sgn(omega) is undefined: the Coulomb term is then static friction of unknown
size up to T_fr. While the wheel is still (|V_w| < WHEEL_STILL_MPS) the observer takes the
smallest force consistent with the data: static friction absorbs up to T_fr of the torque.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slipcli.estimation.filters import backward_difference, lowpass
from slipcli.robot import Plant

WHEEL_STILL_MPS = 1e-3  # below this wheel surface speed the wheel counts as not turning


@dataclass(frozen=True)
class WheelSignals:
    """Observer outputs for one wheel, on the estimator's time base."""

    omega_rad_s: np.ndarray  # LPF[omega], motor side
    omega_dot_rad_s2: np.ndarray  # d/dt LPF[omega]
    force_n: np.ndarray  # F_x_hat, eq. (1) solved for F_x

    def wheel_speed_mps(self, plant: Plant) -> np.ndarray:
        """V_w = (r/G) omega, eq. (3)."""
        return plant.r_over_g_m * self.omega_rad_s


def driving_force(
    torque_nm: np.ndarray, angle_rad: np.ndarray, dt_s: float, tau_s: float, plant: Plant
) -> WheelSignals:
    """Estimate one wheel's driving force F_x from its motor torque and encoder angle."""
    omega_raw = backward_difference(angle_rad, dt_s)
    omega = lowpass(omega_raw, dt_s, tau_s)
    omega_dot = omega_raw  # reuse the buffer: omega_raw is not needed past this line
    omega_dot -= omega
    omega_dot *= 1.0 / tau_s
    # In place from here: these arrays are as long as the log (3.6 M samples an hour).
    force = lowpass(torque_nm, dt_s, tau_s)
    scratch = np.multiply(omega_dot, plant.inertia_kgm2)
    force -= scratch
    np.multiply(omega, plant.viscous_nms_per_rad, out=scratch)
    force -= scratch  # force holds the residual torque LPF[T] - J omega_dot - B omega
    np.sign(omega, out=scratch)
    scratch *= plant.coulomb_nm
    still = np.flatnonzero(np.abs(omega) < WHEEL_STILL_MPS / plant.r_over_g_m)
    scratch[still] = np.clip(force[still], -plant.coulomb_nm, plant.coulomb_nm)
    force -= scratch
    force *= 1.0 / plant.r_over_g_m
    return WheelSignals(omega, omega_dot, force)
