"""First-order low-pass and pseudo-derivative, discretised by the trapezoid rule (Tustin).

The trapezoid rule makes the filter's own identity exact in discrete time: for
y = LPF[u] and y_dot := (u - y) / tau, y[k] - y[k-1] == T_2/2 (y_dot[k] + y_dot[k-1]).
The observer gets d/dt LPF[omega] from it without a second, differently phased filter, and
it is the same rule as eqs. (16) and (17), so the lambda form of the estimator and its
velocity form stay consistent sample by sample.
"""

from __future__ import annotations


def tustin_lowpass(dt_s: float, tau_s: float) -> tuple[float, float]:
    """(alpha, beta) of y[k] = alpha y[k-1] + beta (u[k] + u[k-1]), i.e. 1 / (tau s + 1) for
    the time constant tau_s, sampled at dt_s.
    """
    return (2 * tau_s - dt_s) / (2 * tau_s + dt_s), dt_s / (2 * tau_s + dt_s)
