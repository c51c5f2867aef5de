"""The linear error map of one observer update, measured through the compiled `iso_update`
(test-only: the tests compare it with the paper's matrix (25))."""

from __future__ import annotations

from slipcli.estimation.iso import FDR_GAIN_INTERVAL_S, iso_update


def error_map(
    interval_s: float,
    mass_kg: float,
    gamma_1: float,
    gamma_2: float,
    direction: int = 1,
    gain_interval_s: float = FDR_GAIN_INTERVAL_S,
) -> list[list[float]]:
    """The 2x2 map (e_V, e_F) -> (e_V', e_F') of one update, measured through `iso_update`,
    in the paper's convention of (25): e_V = V_hat - V, e_F = s (F_dr - F_dr_hat).

    Built by applying `iso_update` to unit errors in an ideal interval (true force balance,
    so only e_V and e_F drive dx); tests compare it with matrix (25) entry by entry.
    """
    cols = []
    for e_v, e_f in ((1.0, 0.0), (0.0, 1.0)):
        true_v, true_f = 0.0, 1000.0  # far from the F_dr >= 0 clip: the linear map
        fdr_hat = true_f - direction * e_f
        dx = e_v * interval_s + e_f * interval_s**2 / (2 * mass_kg)
        v_end = true_v + e_v + e_f * interval_s / mass_kg
        v_new, f_new = iso_update(
            dx, v_end, fdr_hat, interval_s, mass_kg, gamma_1, gamma_2, direction, gain_interval_s
        )
        cols.append((v_new - true_v, direction * (true_f - f_new)))
    return [[cols[0][0], cols[1][0]], [cols[0][1], cols[1][1]]]
