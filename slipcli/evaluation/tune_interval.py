"""95 % intervals of tune-fdr's fit: a sandwich over blocks of the run, not the position
residuals' own scatter.

Why the old intervals (innovation OLS) were too narrow for joint fits (F_dr + torque
gain: 2 of 15 covered the truth): the error of the fit is not white noise but the
estimator's model error, concentrated at a few events. At each start from rest the
observer's filtered F_x_hat lags a torque step (measured on a simulated start: F_x_hat
crosses 0.5 F_dr 8 ms after the body moves and reaches the true force after ~40 ms), so
V_hat starts 5-13 mm/s low and keeps that deficit until the next stop; the position error
then grows linearly over the whole drive. The deficit scales with the force step, i.e.
with the torque, so the joint fit absorbs it into torque_scale (+0.1 .. +3 % on constant-
F_dr runs) and, along the F_dr / gain valley, into F_dr (up to 15 %). OLS on the
innovations weighs every window alike and sees a handful of such events as a small,
well-fitted disturbance; the position fit weighs an early start's deficit by all the
positions after it.

The sandwich measures the fit itself: theta_hat - theta = H^-1 J^T r with H = J^T J (J
the Jacobian of the residual r at the fit). r is split exactly into the contributions u_k
of consecutive blocks k (each drive from rest to rest, longer drives cut every BLOCK_S):
a block's position change, and after it the velocity error it left behind, carried as a
ramp until the robot next stops (telescoping: sum_k u_k = r). The score contributions
psi_k = J^T u_k give Cov = H^-1 (K / (K - p)) S H^-1, S the spread of their sum with
adjacent blocks' lag-1 terms (`score_spread`: a block's velocity error is the next one's
to take back, so they are not independent), with Student-t quantiles on K - p degrees of
freedom (K blocks, p parameters). A VO-fused method (B) is judged by its drift
over each VO interval, which is local already: there u_k is the drifts inside block k.

Joint fits take J in the valley's profile coordinates (`profile_jacobians`: F_dr =
F*(others) + u, the other parameters moved along the valley with F_dr refitted) and map
the covariance back. With J in the parameters themselves the joint intervals covered the
truth on 23 and 26 of 40 simulated runs (F_dr, gain) and on 10 and 13 of 40 with F_dr
constant (now 40 / 40 and 34 / 35 of 40). Mostly not a bias the data cannot show, but
that J's slope along the valley was 5.6x off, so the Gauss-Newton step from the truth
predicted a tenth of the fit's error (`bench/bench_tune.py --coverage` prints that ratio);
what is left with F_dr constant is the observer's start bias (README, tune-fdr).

The correlation reported is the sandwich's (how the fitted values' errors go together:
along the valley, 0.99+ for F_dr and the gain).
Whether the logs can tell the parameters apart is checked on the local force balance
instead (`separability`): the position design J^T J is nearly singular along the F_dr /
gain valley on every log (0.998-0.99996 on good 40 s runs), its innovations are not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from slipcli.evaluation.tune import RunProblem

BLOCK_S = 5.0  # drives longer than this are cut into blocks of at most this
SLOPE_S = 0.5  # the velocity error at a block boundary: the residual's slope over this
FLOORS = {
    "fdr_n": 0.05,
    "speed_coeff_ns_per_m": 0.2,
    "torque_scale": 1e-3,
    "turning_resistance_ns_per_rad": 0.2,
}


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


def profile_jacobians(
    runs: list[RunProblem], names, p: np.ndarray, jacs: list[np.ndarray], steps: np.ndarray
) -> tuple[list[np.ndarray], np.ndarray]:
    """Each run's Jacobian in profile coordinates, and the map back to the parameters.

    Coordinates (u, theta_1, ...): F_dr = F*(theta_1, ...) + u, with F*(.) the F_dr that
    minimises the objective for the other parameters theta_j held (the valley's floor).
    Column 0 is d r / d F_dr (`jacs`' first column); column j the derivative along the
    valley, d r / d theta_j + d r / d F_dr dF* / d theta_j, by central differences of
    theta_j +- steps[j] with F_dr refitted there (two Gauss-Newton steps on F_dr alone,
    well conditioned). The parameters' own columns are nearly parallel along the valley
    (|correlation| 0.998-0.99996), so there a small error in either (the residual is not
    smooth across the valley at the 2 % steps: the derivative across it changes by +-25 %
    between steps of 0.3 % and 10 %) swamps the valley's slope (measured on a simulated
    run: 0.24 against a directional 1.36 mm per unit); along the valley the derivative is
    smooth (the same 1.358 for steps 0.3 % to 100 %).

    runs: the runs; names: the parameters (fdr_n first); p: the fit [N, N s/m, -];
    jacs: each run's Jacobian at p; steps: the finite-difference steps [as p].
    Returns (the Jacobians in (u, theta_1, ...), A with d theta = A d(u, theta_1, ...)).
    """
    weights = [1.0 / j.shape[0] for j in jacs]
    jf = [j[:, 0] for j in jacs]
    curv = sum(w * float(c @ c) for w, c in zip(weights, jf, strict=True))

    def refit(q: np.ndarray) -> tuple[float, list[np.ndarray]]:
        q = q.copy()
        for _ in range(2):
            res = [r.residual(dict(zip(names, q, strict=True))) for r in runs]
            grad = sum(w * float(c @ e) for w, c, e in zip(weights, jf, res, strict=True))
            q[0] = max(q[0] - grad / curv, 0.0)
        return q[0], [r.residual(dict(zip(names, q, strict=True))) for r in runs]

    m = p.size
    cols: list[list[np.ndarray]] = [[c] for c in jf]
    a = np.eye(m)
    for k in range(1, m):
        h = steps[k]
        up, down = p.copy(), p.copy()
        up[k] += h
        down[k] = max(p[k] - h, 0.0)
        # start F_dr on the valley as the coordinate Jacobian sees it
        slope = -sum(w * float(c @ j[:, k]) for w, c, j in zip(weights, jf, jacs, strict=True))
        up[0] = max(p[0] + slope / curv * h, 0.0)
        down[0] = max(p[0] - slope / curv * (p[k] - down[k]), 0.0)
        f_up, r_up = refit(up)
        f_down, r_down = refit(down)
        span = up[k] - down[k]
        a[0, k] = (f_up - f_down) / span
        for col, ru, rd in zip(cols, r_up, r_down, strict=True):
            col.append((ru - rd) / span)
    return [np.stack(c, axis=1) for c in cols], a


def blocks(time_s: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """Block boundaries (point indices, first 0, last n - 1) of the points at `time_s` [s]:
    the last point at rest before each drive, and inside a drive every BLOCK_S;
    moving: where the robot moves [bool].
    """
    n = time_s.size
    edges = [0]
    for k in range(1, n):
        if moving[k] and not moving[k - 1] and k - 1 > edges[-1]:
            edges.append(k - 1)
        elif moving[k] and time_s[k] - time_s[edges[-1]] >= BLOCK_S:
            edges.append(k)
    if edges[-1] != n - 1:
        edges.append(n - 1)
    return np.unique(np.array(edges))


def _slope(time_s: np.ndarray, r: np.ndarray, j: int) -> np.ndarray:
    """The residual's slope (velocity error) just before point j, over about SLOPE_S."""
    i = int(np.searchsorted(time_s, time_s[j] - SLOPE_S))
    i = min(i, j - 1)
    if i < 0:
        return np.zeros(r.shape[1:])
    return (r[j] - r[i]) / max(time_s[j] - time_s[i], 1e-12)


def _block_scores(
    time_s: np.ndarray, r: np.ndarray, jac: np.ndarray, moving: np.ndarray, edges: np.ndarray
) -> np.ndarray:
    """psi_k = sum_i J_i u_k(i) for each block k (module docstring). Block k's part u_k is
    its own change of the residual (less the velocity error it inherited) inside it, and
    after it dx_k + dv_k (c(t) - c(t_end)) (the velocity error it left behind), on the clock
    c(t) = min(t, t_stop) that stops when the drive does (t_stop: the first point at rest
    after the block's start; V_hat is 0 there, so no velocity error is carried past it);
    sum_k u_k = r - r[0] exactly, as every block of one drive shares its t_stop.

    On the clock t instead (no stop), each ramp ran to the end of the run and the block
    holding the stop cancelled it over its rest: adjacent blocks' scores then came out
    negatively correlated (lag-1 -0.5), which the independent-block sum counts as spread."""
    t = time_s
    n = t.size
    rate = np.array([_slope(t, r, j) if moving[j] and j > 0 else 0.0 for j in edges])
    rest = np.flatnonzero(~moving)
    # suffix sums of J and of J t: sum over i >= j of J_i, J_i t_i (zero past the end)
    zero = np.zeros((1, jac.shape[1]))
    tail = np.vstack([np.cumsum(jac[::-1], axis=0)[::-1], zero])
    tail_t = np.vstack([np.cumsum((jac * t[:, None])[::-1], axis=0)[::-1], zero])
    out = np.empty((edges.size - 1, jac.shape[1]))
    for k in range(edges.size - 1):
        a, b = edges[k], edges[k + 1]
        later = rest[rest > a]
        stop = int(later[0]) if later.size else n - 1  # the drive's stop (or the end)
        c = np.minimum(t[a : b + 1], t[stop])
        u = r[a : b + 1] - r[a] - rate[k] * (c - c[0])
        dv = rate[k + 1] - rate[k]
        # after b: dv (min(t_i, t_stop) - c_b) = dv (t_i - c_b) up to the stop, then fixed
        e = max(stop, b) + 1
        ramp = (tail_t[b + 1] - tail_t[e]) - c[-1] * (tail[b + 1] - tail[e])
        ramp = ramp + (t[stop] - c[-1] if stop > b else 0.0) * tail[e]
        out[k] = jac[a : b + 1].T @ u + u[-1] * tail[b + 1] + dv * ramp
    return out


def contributions(
    time_s: np.ndarray, r: np.ndarray, moving: np.ndarray, edges: np.ndarray
) -> np.ndarray:
    """u[k, i], block k's part of r at point i, in full (for tests: sum over k is r - r[0]);
    time_s: the points' times; moving: where the robot moves [bool]; edges: `blocks`.
    """
    n = time_s.size
    return np.stack(
        [_block_scores(time_s, r, np.eye(n)[:, [i]], moving, edges)[:, 0] for i in range(n)],
        axis=1,
    )


def _scores(
    run: RunProblem, r: np.ndarray, jac: np.ndarray, moving: np.ndarray | None
) -> np.ndarray:
    """psi_k = J^T u_k for each block k of one run."""
    t = run.time_s
    if moving is None:  # a drift residual (VO-fused method) is local: the drifts per block
        edges = blocks(t, np.ones(t.size, dtype=bool))
        block = np.minimum(
            np.searchsorted(edges, np.arange(t.size), side="right") - 1, edges.size - 2
        )
        return np.array([jac[block == k].T @ r[block == k] for k in range(edges.size - 1)])
    return _block_scores(t, r, jac, moving, blocks(t, moving))


def separability(runs: list[RunProblem], jacs: list[np.ndarray]) -> np.ndarray:
    """Correlation of the parameters in the local force balance: the Jacobian's innovations
    (the change of its mean slope from one window of up to BLOCK_S to the next, at least
    ten windows a run; a drift residual is local already), (D^T D)^-1 normalised;
    `jacs` [residual unit per parameter unit] holds each run's Jacobian. Measured:
    constant speed 0.99997+, the stop-and-go run 0.9986, 30-60 s random runs 0.79-0.985.
    """
    rows = []
    for run, jac in zip(runs, jacs, strict=True):
        if run.kind == "drift":
            rows.append(jac)
            continue
        t = run.time_s
        span = float(t[-1] - t[0]) if t.size > 1 else 0.0
        width = max(1.0, min(BLOCK_S, span / 10))
        b = np.unique(
            np.append(
                np.searchsorted(t, t[0] + width * np.arange(int(span / width) + 1)), t.size - 1
            )
        )
        b = b[np.concatenate([[True], np.diff(t[b]) > 0])]
        e = (jac[b[1:]] - jac[b[:-1]]) / (t[b[1:]] - t[b[:-1]])[:, None]
        rows.append(np.concatenate([e[:1], np.diff(e, axis=0)]))
    d = np.concatenate(rows)
    try:
        inv = np.linalg.inv(d.T @ d)
    except np.linalg.LinAlgError:
        return np.ones((d.shape[1], d.shape[1]))
    sd = np.sqrt(np.abs(np.diag(inv)))
    with np.errstate(invalid="ignore", divide="ignore"):
        return inv / np.outer(sd, sd)


def covariance(runs: list[RunProblem], names, p: np.ndarray):
    """(covariance, its degrees of freedom, correlation, each run's Jacobian) of the
    parameters `names` of `runs` at the fit `p` [N, N s/m, -].
    """
    steps = steps_for(names, p)
    jacs = [jacobian(run, names, p, steps) for run in runs]
    if p.size == 1:
        return (*_sandwich(runs, names, p, jacs), jacs)
    prof, a = profile_jacobians(runs, names, p, jacs, steps)
    cov_u, dof, _ = _sandwich(runs, names, p, prof)
    cov = a @ cov_u @ a.T
    sd = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return cov, dof, corr, jacs


def score_spread(scores: list[np.ndarray]) -> np.ndarray:
    """The covariance of the score sum, sum over blocks of psi_k psi_k^T plus the
    lag-1 cross terms of adjacent blocks of the same run with Bartlett's weight 1/2
    (Newey-West with one lag: positive semi-definite).
    scores: each run's psi_k [m^2 / parameter unit] (blocks x parameters).

    Adjacent blocks are not independent: the velocity error that block k leaves (its ramp
    to the next stop) is the one block k+1 inherits and removes, so with a drifting F_dr
    their scores are negatively correlated (lag-1 correlation -0.53 median over the 40
    drifting runs of `bench_tune.py --coverage`, -0.2 with F_dr constant) and the
    independent-block sum overstated the spread (README "tune-fdr" for the figures). Measured
    on the fits of experiments/interval2-observer-phase.patch: median |error| / se 0.44 where
    0.67 is right, with the lag-1 terms 0.70; longer lags (2, 3) 0.85-0.91 and 36-37 of 40
    covered, narrower than the errors.
    """
    out = 0.0
    for psi in scores:
        out = out + psi.T @ psi
        if psi.shape[0] > 1:
            cross = psi[1:].T @ psi[:-1]
            out = out + 0.5 * (cross + cross.T)
    return np.asarray(out)


def _sandwich(runs: list[RunProblem], names, p: np.ndarray, jacs: list[np.ndarray]):
    """(covariance, degrees of freedom, correlation) from each run's Jacobian `jacs`."""
    q = dict(zip(names, p, strict=True))
    scores = []
    h = np.zeros((p.size, p.size))
    for run, jac in zip(runs, jacs, strict=True):
        out = run.run(q)
        r = run.residual(q, out)
        moving = np.asarray(out.moving, dtype=bool)[run.index] if run.kind != "drift" else None
        w = 1.0 / r.size  # the objective: each run's mean squared error, runs alike
        h += w * jac.T @ jac
        scores.append(w * _scores(run, r, jac, moving))
    m = p.size
    blocks_in_all = sum(len(sc) for sc in scores)
    dof = blocks_in_all - m
    nan = np.full((m, m), np.nan)
    try:
        h_inv = np.linalg.inv(h)
    except np.linalg.LinAlgError:
        return np.full((m, m), np.inf), max(dof, 0), np.ones((m, m))
    if dof < 1:
        return nan, 0, nan
    cov = h_inv @ (score_spread(scores) * (blocks_in_all / dof)) @ h_inv
    sd = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    return cov, dof, corr
