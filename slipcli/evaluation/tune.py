"""Fit the driving resistance: the F_dr (or a + b|V|) that minimises Estimation A's position
error against a reference (truth, or VO poses), over one or several runs together.

Structure used: the observer does not depend on F_dr, so it runs once per log; x_hat is close
to affine in F_dr (about -dF t^2 / 2M while moving), so two integrations give a closed-form
least-squares first guess, and a short bounded refinement on the real estimator (stops and
starts make it only nearly affine) finishes. The uncertainty comes from windows of the runs
(up to 5 s, at least ten per run), each of which measures its own resistance.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import optimize, stats

from slipcli.data import Aligned
from slipcli.errors import LogFormatError
from slipcli.estimation.run import Method, build_problem
from slipcli.estimation.sre import MotionProblem, integrate_fast
from slipcli.robot import Robot

Reference = Literal["truth", "vo"]
Model = Literal["constant", "linear"]
BLOCK_S = 5.0
TRUTH_STRIDE = 10  # truth points used: every 10th sample (100 Hz at 1 kHz)
MIN_SENSITIVITY_M_PER_N = 1e-3


@dataclass(frozen=True)
class RunProblem:
    """One run, ready to be integrated for any F_dr: reference points and their blocks."""

    name: str
    problem: MotionProblem
    index: np.ndarray  # samples at which the reference is compared
    ref_x_m: np.ndarray
    relative: bool  # VO: compare displacements from the first pose (VO's frame is its own)
    block: np.ndarray  # window (of up to BLOCK_S) of each reference point, for the interval
    time_s: np.ndarray

    def positions(self, params: np.ndarray) -> np.ndarray:
        p = dataclasses.replace(
            self.problem,
            fdr0_n=float(params[0]),
            fdr_speed_ns_per_m=float(params[1]) if params.size > 1 else 0.0,
        )
        return integrate_fast(p).x_m

    def residual(self, params: np.ndarray) -> np.ndarray:
        x = self.positions(params)[self.index]
        if self.relative:
            x = x - x[0]
        return x - self.ref_x_m


def prepare(name: str, aligned: Aligned, robot: Robot, reference: Reference | None) -> RunProblem:
    """Observer once, and the reference points (truth if present, else VO; or as asked)."""
    truth = aligned.truth
    if reference is None:
        reference = "truth" if truth is not None and truth.x_m is not None else "vo"
    problem = build_problem(aligned, robot, Method.A)
    t = aligned.time_s
    k0 = problem.start_index
    if reference == "truth":
        if truth is None or truth.x_m is None:
            raise LogFormatError(
                f"{name}: no truth position (gt_x) to fit against; use --reference vo"
            )
        index = np.arange(k0, t.size, TRUTH_STRIDE)
        ok = np.isfinite(truth.x_m)
        ref = np.interp(t[index], truth.time_s[ok], truth.x_m[ok])
        ref = ref - np.interp(t[k0], truth.time_s[ok], truth.x_m[ok]) + problem.x0_m
        relative = False
    else:
        vo = aligned.vo
        if vo is None or vo.time_s.size < 3:
            raise LogFormatError(
                f"{name}: no reference to fit F_dr against: no truth columns and fewer than 3 VO"
                " poses"
            )
        keep = (vo.time_s >= t[k0]) & (vo.time_s <= t[-1])
        index = np.clip(np.searchsorted(t, vo.time_s[keep]), 0, t.size - 1)
        ref = vo.along_track_m()[keep]
        ref = ref - ref[0]
        relative = True
    distance = float(np.sum(np.abs(np.diff(ref)))) if ref.size > 1 else 0.0
    if distance < 0.05:
        raise LogFormatError(
            f"{name}: the robot never moved ({distance * 100:.1f} cm by the"
            f" {reference}): nothing to fit F_dr from"
        )
    span = float(t[index[-1]] - t[index[0]])
    block_s = max(1.0, min(BLOCK_S, span / 10))  # at least ~10 windows per run
    block = np.floor((t[index] - t[index[0]]) / block_s).astype(int)
    return RunProblem(name, problem, index, ref, relative, block, t[index])


@dataclass(frozen=True)
class Fit:
    params: np.ndarray  # [F_dr] or [a, b]
    low: np.ndarray  # 95 % interval
    high: np.ndarray
    rmse_before_m: list[float]
    rmse_after_m: list[float]
    evaluations: int


def _objective(runs: list[RunProblem], params: np.ndarray) -> float:
    """Mean over runs of the mean squared position error (each run weighs the same)."""
    return float(np.mean([np.mean(r.residual(params) ** 2) for r in runs]))


def _jacobian(runs: list[RunProblem], params: np.ndarray, steps: np.ndarray):
    base = [r.residual(params) for r in runs]
    cols = []
    for i, step in enumerate(steps):
        shifted = params.copy()
        shifted[i] += step
        cols.append([(r.residual(shifted) - b) / step for r, b in zip(runs, base, strict=True)])
    # per run: (points, parameters)
    return base, [np.stack([c[k] for c in cols], axis=1) for k in range(len(runs))]


def _weighted_normal(base, jac, weights) -> tuple[np.ndarray, np.ndarray]:
    a = sum(w * (j.T @ j) / j.shape[0] for j, w in zip(jac, weights, strict=True))
    g = sum(w * (j.T @ r) / j.shape[0] for j, r, w in zip(jac, base, weights, strict=True))
    return a, g


def fit(runs: list[RunProblem], start: np.ndarray) -> Fit:
    """Fit params (length 1: constant F_dr; 2: a + b|V|) to all runs together."""
    start = np.asarray(start, dtype=float)
    steps = np.array([0.5, 5.0])[: start.size]
    base, jac = _jacobian(runs, start, steps)
    sens = np.sqrt(np.mean(np.concatenate([j[:, 0] for j in jac]) ** 2))
    if sens < MIN_SENSITIVITY_M_PER_N:
        raise LogFormatError(
            f"too little motion to tell F_dr apart: 1 N changes the position by only"
            f" {sens * 1e3:.2f} mm (rms) in {', '.join(r.name for r in runs)}"
        )
    weights = np.ones(len(runs))
    a, g = _weighted_normal(base, jac, weights)
    guess = np.maximum(start - np.linalg.solve(a, g), 0.0)
    evaluations = 1 + start.size
    if start.size == 1:
        res = optimize.minimize_scalar(
            lambda f: _objective(runs, np.array([f])),
            bounds=(max(0.0, guess[0] - 1.0), guess[0] + 1.0),
            method="bounded",
            options={"xatol": 1e-3},
        )
        best = np.array([res.x])
    else:
        res = optimize.minimize(
            lambda q: _objective(runs, q),
            guess,
            method="L-BFGS-B",
            bounds=[(0.0, None), (0.0, None)],
            options={"maxiter": 30},
        )
        best = res.x
    evaluations += int(res.nfev)  # integrations of every run: Jacobian plus refinement
    low, high = _window_interval(runs, best)
    return Fit(
        params=best,
        low=low,
        high=high,
        rmse_before_m=[float(np.sqrt(np.mean(b**2))) for b in base],  # residuals at start
        rmse_after_m=[float(np.sqrt(np.mean(r.residual(best) ** 2))) for r in runs],
        evaluations=evaluations,
    )


def _window_interval(runs: list[RunProblem], best: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """95 % interval from nearly independent windows of the runs.

    Position errors accumulate, so blocks of them are not independent; the change of the
    velocity error over a window is: while moving, d(v_hat - v)/dt = (F_dr - F_dr_hat) / M.
    Each window thus measures its own resistance, F_w = F_dr_hat + M dv_e / T_moving, and
    the spread of the F_w (regressed on the window's mean |V| for the linear model) gives
    the standard error of the fit.
    """
    rows, values = [], []
    for r in runs:
        result = integrate_fast(
            dataclasses.replace(
                r.problem,
                fdr0_n=float(best[0]),
                fdr_speed_ns_per_m=float(best[1]) if best.size > 1 else 0.0,
            )
        )
        t = r.time_s
        if t.size < 4:
            continue
        v_err = np.gradient(r.residual(best), t)
        moving = result.moving[r.index]
        speed = np.abs(result.v_mps[r.index])
        dt = np.diff(t, prepend=t[0])
        for b in np.unique(r.block):
            w = np.flatnonzero(r.block == b)
            t_moving = float(np.sum(dt[w][moving[w]]))
            if w.size < 2 or t_moving < 0.5:
                continue
            f_w = best[0] + r.problem.mass_kg * (v_err[w[-1]] - v_err[w[0]]) / t_moving
            if best.size > 1:
                f_w += best[1] * float(np.mean(speed[w][moving[w]]))
            rows.append([1.0, float(np.mean(speed[w][moving[w]]))][: best.size])
            values.append(f_w)
    if len(values) <= best.size + 1:
        nan = np.full(best.size, np.nan)
        return nan, nan
    x, y = np.array(rows), np.array(values)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    dof = y.size - best.size
    sigma2 = float(np.sum((y - x @ coef) ** 2)) / dof
    cov = sigma2 * np.linalg.inv(x.T @ x)
    half = stats.t.ppf(0.975, dof) * np.sqrt(np.diag(cov))
    return best - half, best + half


def error_curve(
    runs: list[RunProblem], params: np.ndarray, span_n: float = 2.0, points: int = 21
) -> tuple[np.ndarray, np.ndarray]:
    """RMSE (all runs) as F_dr (or a) varies around the optimum, for the plot."""
    values = np.linspace(max(0.0, params[0] - span_n), params[0] + span_n, points)
    rmse = []
    for v in values:
        q = params.copy()
        q[0] = v
        rmse.append(np.sqrt(_objective(runs, q)))
    return values, np.array(rmse)
