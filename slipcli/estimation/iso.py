"""Instantaneous speed observer (paper Sec. IV): correct V_hat and F_dr_hat when a VO pose arrives.

With dx = x_hat[m,K] - x_VO[m+1] (estimate minus measurement), T1 the actual time since the
previous pose, dV the velocity error at the start of that interval and dF = F_dr_hat - F_dr,
the position error is dx = dV T1 - s dF T1^2 / (2M) (s = +1 driving forward, -1 reversing;
the paper's robot only drives forward). Eqs. (18)-(24), with two corrections from NOTES.md
(checked by tests on simulated data):

- eq. (19) carries gamma_2, not gamma_1;
- eq. (23) has the wrong sign on its last term: the velocity error at the end of the
  interval is dV - s (T1/M) dF, so V_hat[m+1,0] = V_hat[m,K] - dV_hat + s (T1/M) dF_hat.

The error map of one update is then [[-g2, -s g1 T1/(2M)], [s 2M g2/T1, g1]] (matrix (25)
up to the sign convention of dF): trace g1 - g2, determinant 0, eigenvalues 0 and g1 - g2.
"""

from __future__ import annotations

from slipcli.estimation.compiled import compiled


@compiled
def iso_update(
    dx_m: float,
    v_mps: float,
    fdr_n: float,
    interval_s: float,
    mass_kg: float,
    gamma_1: float,
    gamma_2: float,
    direction: int,
) -> tuple[float, float]:
    """One observer update from the position error dx_m = x_hat - x_VO over `interval_s`:
    (V_hat[m+1, 0], F_dr_hat[m+1]). Compiled: the integrator's kernel calls it (sre.py)."""
    dv = gamma_1 * dx_m / interval_s  # eq. (20)
    dfdr = -direction * 2.0 * mass_kg * gamma_2 * dx_m / interval_s**2  # eq. (21)
    fdr_new = fdr_n - dfdr  # eq. (22)
    v_new = v_mps - dv + direction * interval_s / mass_kg * dfdr  # eq. (23), sign corrected
    if fdr_new < 0.0:
        # A resistance cannot push the robot; the stiction model needs F_dr >= 0.
        fdr_new = 0.0
    return v_new, fdr_new


def error_map(
    interval_s: float, mass_kg: float, gamma_1: float, gamma_2: float, direction: int = 1
) -> list[list[float]]:
    """The 2x2 map (dV, dF) -> (dV', dF') of one update, measured through `iso_update`.

    Built by applying `iso_update` to unit errors in an ideal interval (true force balance,
    so only dV and dF drive dx); tests compare its eigenvalues with matrix (25).
    """
    cols = []
    for dv0, df0 in ((1.0, 0.0), (0.0, 1.0)):
        true_v, true_f = 0.0, 1000.0  # far from the F_dr >= 0 clip: the linear map
        dx = dv0 * interval_s - direction * df0 * interval_s**2 / (2 * mass_kg)
        v_end = true_v + dv0 - direction * df0 * interval_s / mass_kg
        v_new, f_new = iso_update(
            dx, v_end, true_f + df0, interval_s, mass_kg, gamma_1, gamma_2, direction
        )
        cols.append((v_new - true_v, f_new - true_f))
    return [[cols[0][0], cols[1][0]], [cols[0][1], cols[1][1]]]
