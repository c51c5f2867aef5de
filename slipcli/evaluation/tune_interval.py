"""95 % intervals of tune-fdr's fit, from innovations rather than position residuals.

Position residuals accumulate, so neighbours are not independent. The residual is cut
into windows (up to 5 s, at least ten per run); the change of the mean velocity error from
one window to the next is a local innovation: the force error over the two windows, over M
(while moving, d(v_hat - v)/dt = (sum F_x_hat - F_dr_hat - (sum F_x - F_dr)) / M, eq. (2)).
The innovations are regressed on those of the fit's Jacobian; their spread gives the
standard errors and the correlation of the parameters.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from slipcli.evaluation.tune import RunProblem

BLOCK_S = 5.0
FLOORS = {"fdr_n": 0.05, "speed_coeff_ns_per_m": 0.2, "torque_scale": 1e-3}


def steps_for(names: tuple[str, ...], p: np.ndarray) -> np.ndarray:
    """Finite-difference steps: 2 % of each value of `p` [N, N s/m, -] (at least 0.05 N,
    0.2 N s/m) for the parameters `names`.
    """
    return np.array([max(0.02 * abs(v), FLOORS[n]) for n, v in zip(names, p, strict=True)])


def jacobian(run: RunProblem, names, p: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """d residual / d parameter of `run` by central differences (one side at a zero bound),
    at the values `p` [N, N s/m, -] of the parameters `names`, with the steps `steps`
    [same units] (`steps_for`).
    """
    cols = []
    for i, h in enumerate(steps):
        up, down = p.copy(), p.copy()
        up[i] += h
        down[i] = max(p[i] - h, 0.0)
        r_up = run.residual(dict(zip(names, up, strict=True)))
        r_down = run.residual(dict(zip(names, down, strict=True)))
        cols.append((r_up - r_down) / (up[i] - down[i]))
    return np.stack(cols, axis=1)


def _windows(run: RunProblem) -> np.ndarray:
    """Boundaries (point indices) of windows of up to BLOCK_S, at least ~10 per run."""
    t = run.time_s
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    block = max(1.0, min(BLOCK_S, span / 10))
    edges = np.searchsorted(t, t[0] + block * np.arange(int(span / block) + 1))
    return np.unique(np.append(edges, t.size - 1))


def _innovations(run: RunProblem, r: np.ndarray, jac: np.ndarray) -> tuple[np.ndarray, ...]:
    """(d, D J): the innovations of one run's residual and of its Jacobian.

    Positions accumulate: with e_u the mean velocity error over window u, the innovations are
    d_0 = e_0, d_u = e_u - e_(u-1), local (the force error over two windows, over M). A drift
    residual (a VO-fused method) is local already: one innovation per VO interval.
    """
    if run.kind == "drift":
        return r, jac
    t = run.time_s
    b = _windows(run)
    b = b[np.concatenate([[True], np.diff(t[b]) > 0])]
    b0, b1 = b[:-1], b[1:]
    both = np.column_stack([r, jac])
    e = (both[b1] - both[b0]) / (t[b1] - t[b0])[:, None]
    d = np.concatenate([e[:1], np.diff(e, axis=0)])
    return d[:, 0], d[:, 1:]


def covariance(runs: list[RunProblem], names, p: np.ndarray):
    """(covariance, its degrees of freedom, correlation, each run's Jacobian) of the
    parameters `names` at the fit `p` [N, N s/m, -].

    The innovations d of all runs are regressed on those of the Jacobian, d = D J beta + e:
    beta is what the local force balance says is left to correct, and its OLS covariance
    s^2 (D J^T D J)^-1 what the local noise allows. The position fit weighs the windows
    differently (early errors last), so beta is not zero; the interval adds beta^2 to the
    variance: it is at least as wide as the two estimates disagree.
    """
    q = dict(zip(names, p, strict=True))
    steps = steps_for(names, p)
    jacs, ds, djs = [], [], []
    for run in runs:
        jac = jacobian(run, names, p, steps)
        d, dj = _innovations(run, run.residual(q), jac)
        jacs.append(jac)
        ds.append(d)
        djs.append(dj)
    d, dj = np.concatenate(ds), np.concatenate(djs)
    m = p.size
    dof = d.size - m
    if dof < 1:
        nan = np.full((m, m), np.nan)
        return nan, 0, nan, jacs
    beta, *_ = np.linalg.lstsq(dj, d, rcond=None)
    s2 = float(np.sum((d - dj @ beta) ** 2)) / dof
    try:
        ols = s2 * np.linalg.inv(dj.T @ dj)
    except np.linalg.LinAlgError:
        inf = np.full((m, m), np.inf)
        return inf, dof, np.ones((m, m)), jacs
    sd = np.sqrt(np.diag(ols))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = ols / np.outer(sd, sd)
    return ols + np.diag(beta**2), dof, corr, jacs
