"""Fit the driving resistance F_dr (or a + b|V|), and optionally the torque gain, that
minimise an estimator's position error against a reference (truth, or VO poses), over one
or several runs together.

The error is not smooth in F_dr: with F_dr_hat above the cruise force the estimator parks,
so it is a V with a plateau on its right, and nothing here assumes it affine. The search is
global on the real estimator: for given other parameters, F_dr is scanned over 0 .. the
largest drive force in the logs (above it nothing moves) and refined by Brent inside the
best scan point's bracket (a profile); the other parameters are scanned on that profile
(torque scale on a log grid, start / 10 .. start * 10) and refined the same way (Brent, or
Nelder-Mead for two). The start is always evaluated, and a fit worse than it is never
returned. Intervals: tune_interval.py.

Calibration fits the physical model: the estimator is evaluated with the traction bound off
(`MotionProblem.traction_bound = False`: eq. (2) integrated by (16), (17), unconstrained by
the wheel speed), while the estimate the user runs keeps it. With the bound, A with F_dr_hat
below the truth just follows the wheels, so the error is flat or one-sided below the true
F_dr and its minimum is not the mean (measured: 12 +- 1 N fitted 11.11 N, 14 +- 3 N 12.45 N,
the 1.25x-torque joint fit a wrong basin); without it every issue-13 case is within 3 %.
The rest rules stay (resistance opposes motion and never reverses it; a robot at rest
leaves rest only when the wheels drive): they are part of that physical model, and with
them every fit is within 3 % of the truth (tests/test_tune.py).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import optimize
from scipy.special import stdtrit

from slipcli.data import Aligned
from slipcli.errors import ConfigError, LogFormatError
from slipcli.estimation.run import Method, build_problem
from slipcli.estimation.sre import integrate_fast
from slipcli.evaluation.tune_interval import covariance
from slipcli.robot import Robot

Reference = Literal["truth", "vo"]
TRUTH_STRIDE = 10  # truth points used: every 10th sample (100 Hz at 1 kHz)
MIN_SENSITIVITY_M_PER_N = 1e-3
SCALE_RANGE = 10.0  # torque scale searched over start / 10 .. start * 10
# |correlation| above this: the logs cannot tell the parameters apart (measured: constant
# speed 0.99997+, the stop-and-go run 0.9986, 30-60 s random runs 0.79-0.985)
MAX_CORRELATION = 0.9995
FLAT_CHANGE = 0.01  # RMSE changing < 1 % for a 10 % parameter change: the surface is flat
# Joint fits: the best RMSE (F_dr refitted) rising < 10x for a 10 % change of the other
# parameter leaves F_dr and it along a valley; on simulated 30 s runs such fits were off by
# 2-15 % in torque_scale and 10-50 % in F_dr, while those rising more were within 1.3 % / 4 %.
WEAK_RISE = 10.0
GRID_F, GRID_SCALE, GRID_SPEED = 16, 9, 7
FDR, SPEED, SCALE = "fdr_n", "speed_coeff_ns_per_m", "torque_scale"
UNITS = {FDR: "N", SPEED: "N s/m", SCALE: ""}


def robot_with(robot: Robot, params: dict[str, float]) -> Robot:
    """`robot` with the values of `params` (fdr_n [N], speed_coeff_ns_per_m [N s/m],
    torque_scale [-]).
    """
    plant = robot.plant
    plant = dataclasses.replace(
        plant,
        driving_resistance_n=params.get(FDR, plant.driving_resistance_n),
        driving_resistance_speed_ns_per_m=params.get(
            SPEED, plant.driving_resistance_speed_ns_per_m
        ),
        torque_scale=params.get(SCALE, plant.torque_scale),
    )
    return dataclasses.replace(robot, plant=plant)


class _Integrated:
    """Estimations A and B: the observer runs once per torque scale (it does not depend on
    F_dr), then only the compiled integrator per F_dr."""

    def __init__(self, aligned: Aligned, robot: Robot, method: Method):
        self.aligned, self.robot, self.method = aligned, robot, method
        self.cache: dict[float, object] = {}
        self.speed0 = robot.plant.driving_resistance_speed_ns_per_m

    def problem(self, scale: float):
        if scale not in self.cache:
            if len(self.cache) >= 2:
                self.cache.pop(next(iter(self.cache)))
            robot = robot_with(self.robot, {SCALE: scale})
            self.cache[scale] = build_problem(self.aligned, robot, self.method)
        return self.cache[scale]

    def __call__(self, params: dict[str, float]):
        p = dataclasses.replace(
            self.problem(params.get(SCALE, self.robot.plant.torque_scale)),
            fdr0_n=params[FDR],
            fdr_speed_ns_per_m=params.get(SPEED, self.speed0),
            traction_bound=False,  # calibration fits the physical model (module docstring)
        )
        return integrate_fast(p)

    def drive_force_n(self, scale: float) -> float:
        """Largest sustained drive force at this scale (99.9th percentile of |sum F_x_hat|)."""
        return float(np.percentile(np.abs(self.problem(scale).force_sum_n), 99.9))


# The estimator the fit runs for each --method, and whether that method fuses VO (against
# VO its residual is then the drift over each VO interval). kalman / smoothed are not here:
# they estimate F_dr as a state, the robot file's value is only its prior (and scales the
# noise levels fitted per log), so their VO innovations are not a function of it with a
# minimum at the truth (measured on a 60 s 14 N run: non-monotone, lowest at 24 N).
ESTIMATORS: dict[Method, tuple[type[_Integrated], bool]] = {
    Method.A: (_Integrated, False),
    Method.B: (_Integrated, True),
}


@dataclass(frozen=True)
class RunProblem:
    """One run, ready to be estimated for any parameters: its reference points."""

    name: str
    run: _Integrated
    index: np.ndarray  # samples at which the reference is compared
    ref_x_m: np.ndarray  # reference positions at `ref_time_s`
    ref_time_s: np.ndarray
    kind: Literal["absolute", "relative", "drift"]  # truth; VO displacements; VO drift (fused)

    @property
    def time_s(self) -> np.ndarray:
        """Times of the residual's points (drift: each VO pose after the first)."""
        return self.ref_time_s[1:] if self.kind == "drift" else self.ref_time_s

    @property
    def top_speed_mps(self) -> float:
        speed = np.abs(np.diff(self.ref_x_m)) / np.maximum(np.diff(self.ref_time_s), 1e-9)
        return float(np.percentile(speed, 99)) if speed.size else 0.0

    def residual(self, params: dict[str, float], outcome=None) -> np.ndarray:
        """Estimate minus reference at each point (drift: x_hat - x_VO before each update) [m].

        params: the parameters to estimate with [their units, `robot_with`]; outcome: an
        estimate already made with them, or None to make it.
        """
        out = self.run(params) if outcome is None else outcome
        if self.kind == "drift":
            return np.asarray(out.update_dx_m, dtype=float)
        x = out.x_m[self.index]
        if self.kind == "relative":
            x = x - x[0]
        return x - self.ref_x_m


def prepare(
    name: str,
    aligned: Aligned,
    robot: Robot,
    reference: Reference | None,
    method: Method | str = Method.A,
) -> RunProblem:
    """Observer once, and the reference points (truth if present, else VO; or as asked).

    Against VO, a method that fuses VO (B) is judged by its drift over each VO interval, the
    others by their displacement from the first pose (VO's frame is its own).
    name: the run's name in the report; aligned: its log; robot: the starting robot.
    """
    method = Method(method)
    if method not in ESTIMATORS:
        raise ConfigError(
            f"--method {method.value}: tune-fdr fits A or B only; {method.value} estimates F_dr"
            " itself (the robot file's value is only its starting guess)"
        )
    factory, fuses_vo = ESTIMATORS[method]
    truth, vo = aligned.truth, aligned.vo
    if reference is None:
        reference = "truth" if truth is not None and truth.x_m is not None else "vo"
    if (reference == "vo" or fuses_vo) and (vo is None or vo.time_s.size < 3):
        raise LogFormatError(
            f"{name}: no reference to fit F_dr against: no truth columns and fewer than 3 VO poses"
            if reference == "vo"
            else f"{name}: method {method.value} needs at least 3 VO poses to be fitted"
        )
    run = factory(aligned, robot, method)
    problem = run.problem(robot.plant.torque_scale)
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
        times, kind = t[index], "absolute"
    else:
        keep = (vo.time_s >= t[k0]) & (vo.time_s <= t[-1])
        index = np.clip(np.searchsorted(t, vo.time_s[keep]), 0, t.size - 1)
        ref = vo.along_track_m()[keep]
        ref = ref - ref[0]
        times, kind = vo.time_s[keep], "drift" if fuses_vo else "relative"
    distance = float(np.sum(np.abs(np.diff(ref)))) if ref.size > 1 else 0.0
    if distance < 0.05:
        raise LogFormatError(
            f"{name}: the robot never moved ({distance * 100:.1f} cm by the"
            f" {reference}): nothing to fit F_dr from"
        )
    if kind == "drift" and ref.size < 4:
        raise LogFormatError(f"{name}: fewer than 4 VO poses in the estimated span")
    return RunProblem(name, run, index, ref, times, kind)


@dataclass(frozen=True)
class Fit:
    names: tuple[str, ...]
    params: np.ndarray
    low: np.ndarray  # 95 % interval
    high: np.ndarray
    correlation: np.ndarray
    rmse_before_m: list[float]  # per run, at the start values
    rmse_after_m: list[float]
    rmse_start_m: float  # all runs together (root of the fitted objective)
    rmse_fit_m: float
    evaluations: int
    warnings: tuple[str, ...]


class _Search:
    """Cached objective, the F_dr profile, and the outer scans."""

    def __init__(self, runs: list[RunProblem], names: tuple[str, ...], start: np.ndarray):
        self.runs, self.names, self.start = runs, names, start
        self.seen: dict[tuple[float, ...], float] = {}
        self.base_scale = runs[0].run.robot.plant.torque_scale

    def params(self, p: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, p, strict=True)}

    def objective(self, p: np.ndarray) -> float:
        """Mean over runs of the mean squared error (each run weighs the same)."""
        key = tuple(float(v) for v in p)
        if key not in self.seen:
            q = self.params(p)
            self.seen[key] = float(np.mean([np.mean(r.residual(q) ** 2) for r in self.runs]))
        return self.seen[key]

    def scale_of(self, p: np.ndarray) -> float:
        return float(p[self.names.index(SCALE)]) if SCALE in self.names else self.base_scale

    def fdr_high(self, scale: float) -> float:
        """Above the largest drive force in the logs the estimator never moves: a plateau."""
        return max(max(r.run.drive_force_n(scale) for r in self.runs), 1e-3)

    def profile(self, rest: np.ndarray) -> tuple[float, np.ndarray]:
        """min over F_dr with the other parameters at `rest`: a scan over 0 .. the largest
        drive force, then Brent inside the best scan point's bracket."""

        def full(f: float) -> np.ndarray:
            return np.concatenate([[f], rest])

        grid = np.linspace(0.0, self.fdr_high(self.scale_of(full(0.0))), GRID_F)
        values = [self.objective(full(f)) for f in grid]
        i = int(np.argmin(values))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, GRID_F - 1)]
        res = optimize.minimize_scalar(
            lambda f: self.objective(full(f)),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-4 * max(1.0, grid[i])},
        )
        best = full(float(res.x)) if res.fun < values[i] else full(float(grid[i]))
        return self.objective(best), best

    def axis(self, name: str) -> tuple[np.ndarray, Callable[[float], float]]:
        """Scan grid of an outer parameter in search coordinates, and the map back."""
        i = self.names.index(name)
        if name == SCALE:  # a gain: a log grid around the start
            c, span = float(np.log(self.start[i])), float(np.log(SCALE_RANGE))
            return np.linspace(c - span, c + span, GRID_SCALE), lambda u: float(np.exp(u))
        # b of F_dr = a + b|V|: 0 .. what alone would balance the largest drive force at
        # the top speed of the references.
        top = max(max(r.top_speed_mps for r in self.runs), 0.05)
        high = self.fdr_high(self.scale_of(self.start)) / top
        return np.linspace(0.0, high, GRID_SPEED), lambda u: max(float(u), 0.0)

    def run(self) -> np.ndarray:
        """The global optimum: profile in F_dr, scanned and refined over the rest."""
        outer = self.names[1:]
        if not outer:
            return self.profile(np.zeros(0))[1]
        axes = [self.axis(n) for n in outer]

        def decode(u: np.ndarray) -> np.ndarray:
            return np.array([to(v) for v, (_, to) in zip(u, axes, strict=True)])

        def prof(u: np.ndarray) -> float:
            return self.profile(decode(u))[0]

        mesh = np.meshgrid(*[a[0] for a in axes], indexing="ij")
        cells = np.stack([m.ravel() for m in mesh], axis=1)
        scores = [prof(c) for c in cells]
        cell = cells[int(np.argmin(scores))]
        step = np.array([a[0][1] - a[0][0] for a in axes])
        if len(outer) == 1:
            grid = axes[0][0]
            res = optimize.minimize_scalar(
                lambda u: prof(np.array([u])),
                bounds=(max(grid[0], cell[0] - step[0]), min(grid[-1], cell[0] + step[0])),
                method="bounded",
                options={"xatol": 1e-4 * step[0]},
            )
            u = np.array([res.x])
        else:
            simplex = np.vstack([cell, cell + np.diag(step / 2)])
            res = optimize.minimize(
                prof,
                cell,
                method="Nelder-Mead",
                options={"initial_simplex": simplex, "xatol": 1e-4, "maxfev": 80},
            )
            u = res.x
        candidates = [self.profile(decode(u)), self.profile(decode(cell))]
        return min(candidates, key=lambda c: c[0])[1]


def _label(name: str, value: float) -> str:
    return f"{name} = {value:.4g}{(' ' + UNITS[name]) if UNITS[name] else ''}"


def fit(runs: list[RunProblem], names: tuple[str, ...], start: np.ndarray) -> Fit:
    """Fit `names` (fdr_n first; then speed_coeff_ns_per_m and/or torque_scale) to all
    runs together, from `start` (the robot file's values [N, N s/m, -] in `names`' order).
    """
    start = np.asarray(start, dtype=float)
    search = _Search(runs, names, start)
    start_value = search.objective(start)
    best = search.run()
    notes: list[str] = []
    if not search.objective(best) < start_value:
        best = start
        notes.append("no parameters with a lower error than the start: kept the start values")
    p = search.params(best)
    before = [float(np.sqrt(np.mean(r.residual(search.params(start)) ** 2))) for r in runs]
    after = [float(np.sqrt(np.mean(r.residual(p) ** 2))) for r in runs]
    cov, dof, corr, jacs = covariance(runs, names, best)
    evaluations = len(search.seen) + (2 * best.size + 1) * len(runs)
    # rms position change per N of F_dr (VO-fused drifts are judged by flatness instead)
    cols = [j[:, 0] for r, j in zip(runs, jacs, strict=True) if r.kind != "drift"]
    sens = float(np.sqrt(np.mean(np.concatenate(cols) ** 2))) if cols else np.inf
    if sens < MIN_SENSITIVITY_M_PER_N:
        raise LogFormatError(
            f"too little motion to tell F_dr apart: 1 N changes the position by only"
            f" {sens * 1e3:.2f} mm (rms) in {', '.join(r.name for r in runs)}"
        )
    sd = np.sqrt(np.diag(cov))
    if best.size > 1:
        _check_separable(runs, names, corr)
    half = stdtrit(dof, 0.975) * sd if dof >= 1 else np.full(best.size, np.nan)
    notes += _bound_notes(search, best)
    notes += _flat_notes(search, best)
    notes += _valley_notes(search, best)
    return Fit(
        names=names,
        params=best,
        low=best - half,
        high=best + half,
        correlation=corr,
        rmse_before_m=before,
        rmse_after_m=after,
        rmse_start_m=float(np.sqrt(start_value)),
        rmse_fit_m=float(np.sqrt(search.objective(best))),
        evaluations=evaluations,
        warnings=tuple(notes),
    )


def _check_separable(runs: list[RunProblem], names, corr: np.ndarray) -> None:
    """Refuse a joint fit whose parameters the logs cannot tell apart."""
    m = len(names)
    worst, pair = 0.0, (0, 1)
    for i in range(m):
        for j in range(i + 1, m):
            c = corr[i, j]
            if not np.isfinite(c) or abs(c) > worst:
                worst, pair = (1.0 if not np.isfinite(c) else abs(c)), (i, j)
    if worst > MAX_CORRELATION:
        a, b = names[pair[0]], names[pair[1]]
        raise LogFormatError(
            f"{', '.join(r.name for r in runs)}: cannot tell {a} from {b} apart (correlation"
            f" {worst:.4f} > {MAX_CORRELATION}): the logs need acceleration and braking, not"
            f" only constant speed; fit {a} alone, or add logs that change speed"
        )


def _bound_notes(search: _Search, best: np.ndarray) -> list[str]:
    notes = []
    names = search.names
    high = search.fdr_high(search.scale_of(best))
    if best[0] <= 1e-3 * high:
        notes.append(f"{_label(FDR, best[0])} sits on its lower bound 0 N")
    elif best[0] >= (1 - 1e-3) * high:
        notes.append(
            f"{_label(FDR, best[0])} sits on the largest drive force in the logs: the estimator"
            " never moves there (a plateau of the error)"
        )
    for n in names[1:]:
        grid, to = search.axis(n)
        i = names.index(n)
        lo, hi = to(grid[0]), to(grid[-1])
        if best[i] <= lo * (1 + 1e-3) + 1e-9 or best[i] >= hi * (1 - 1e-3):
            notes.append(
                f"{_label(n, best[i])} sits on a bound of its search range {lo:.4g} .. {hi:.4g}"
            )
    return notes


def _flat_notes(search: _Search, best: np.ndarray) -> list[str]:
    """Say so when a 10 % change of a parameter changes the RMSE by less than 1 %."""
    notes = []
    floor = {FDR: 0.5, SPEED: 1.0, SCALE: 0.01}
    rmse = np.sqrt(search.objective(best))
    for i, n in enumerate(search.names):
        h = max(0.1 * abs(best[i]), floor[n])
        rises = []
        for sign in (1, -1):
            q = best.copy()
            q[i] = max(q[i] + sign * h, 0.0)
            rises.append(np.sqrt(search.objective(q)) - rmse)
        if max(rises) < FLAT_CHANGE * max(rmse, 1e-9):
            notes.append(
                f"the error is flat in {n}: changing it by {h:.3g} changes the RMSE by less than"
                f" {100 * FLAT_CHANGE:g} %; the logs do not determine it"
            )
    return notes


def _valley_notes(search: _Search, best: np.ndarray) -> list[str]:
    """Joint fits: how much the best RMSE (F_dr refitted) rises when the other parameter
    moves by 10 %; say so when the valley along which they trade is nearly flat."""
    notes = []
    rmse = np.sqrt(search.objective(best))
    for i, n in enumerate(search.names[1:], start=1):
        h = 0.1 * best[i] if n == SCALE else max(0.1 * best[i], 1.0)
        rises = []
        for sign in (1, -1):
            rest = best[1:].copy()
            rest[i - 1] = max(best[i] + sign * h, 1e-9 if n == SCALE else 0.0)
            rises.append(np.sqrt(search.profile(rest)[0]) / max(rmse, 1e-12) - 1.0)
        if min(rises) < WEAK_RISE:
            notes.append(
                f"{n} is weakly determined: changing it by {h:.3g} (F_dr refitted) raises the"
                f" RMSE only {100 * min(rises):.0f} %; expect errors of several % in {n} and"
                " more in F_dr; use longer logs with more starts, stops and speed changes"
            )
    return notes


def error_surface(runs: list[RunProblem], result: Fit, points: int = 11):
    """RMSE (all runs) around the optimum, for the plot: over F_dr (a) alone, or over F_dr
    and the second fitted parameter (torque_scale if fitted), the others at the fit.

    result: the fit; points: grid points per axis.
    Returns (names, axes, rmse): one axis and a curve, or two axes and a grid [y, x].
    """
    search = _Search(runs, result.names, result.params)
    p = result.params

    def span(i: int) -> np.ndarray:
        width = result.high[i] - result.low[i]
        floor = {FDR: 0.3, SPEED: 1.0, SCALE: 0.02}[result.names[i]]
        s = max(2 * width, floor, 0.05 * abs(p[i])) if np.isfinite(width) else 0.2 * abs(p[i])
        s = max(s, floor)
        return np.linspace(max(p[i] - s, 0.0), p[i] + s, points)

    xs = span(0)
    if p.size == 1:
        curve = np.array([np.sqrt(search.objective(np.array([x]))) for x in xs])
        return (FDR,), (xs,), curve
    j = result.names.index(SCALE) if SCALE in result.names else 1
    ys = span(j)
    grid = np.empty((ys.size, xs.size))
    for a, y in enumerate(ys):
        for b, x in enumerate(xs):
            q = p.copy()
            q[0], q[j] = x, y
            grid[a, b] = np.sqrt(search.objective(q))
    return (FDR, result.names[j]), (xs, ys), grid
