"""First-order low-pass and pseudo-derivative, discretised by the trapezoid rule (Tustin).

The trapezoid rule makes the filter's own identity exact in discrete time: for
y = LPF[u] and y_dot := (u - y) / tau, y[k] - y[k-1] == T_2/2 (y_dot[k] + y_dot[k-1]).
The observer gets d/dt LPF[omega] from it without a second, differently phased filter, and
it is the same rule as eqs. (16) and (17), so the lambda form of the estimator and its
velocity form stay consistent sample by sample.
"""

from __future__ import annotations

import numpy as np
from scipy import signal


def lowpass(u: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """y = u / (tau s + 1) by Tustin, starting at rest at u[0]; returns a new array."""
    alpha = (2 * tau_s - dt_s) / (2 * tau_s + dt_s)
    beta = dt_s / (2 * tau_s + dt_s)
    b = np.array([beta, beta])
    a = np.array([1.0, -alpha])
    zi = signal.lfilter_zi(b, a) * u[0]
    y, _ = signal.lfilter(b, a, u, zi=zi)
    return y


def backward_difference(angle: np.ndarray, dt_s: float) -> np.ndarray:
    """Raw angular velocity (theta[k] - theta[k-1]) / dt, the first sample repeating the second."""
    rate = np.empty_like(angle, dtype=np.float64)
    np.subtract(angle[1:], angle[:-1], out=rate[1:])
    rate[1:] *= 1.0 / dt_s
    rate[0] = rate[1] if angle.size > 1 else 0.0
    return rate
