"""Fit the driving resistance F_dr (or a + b|V|), and optionally the torque gain, that
minimise an estimator's position error against a reference (truth, or VO poses), over one
or several runs together.

The error is not smooth in F_dr: with F_dr_hat above the cruise force the estimator parks,
so it is a V with a plateau on its right, and nothing here assumes it affine. The search is
global on the real estimator: for given other parameters, F_dr is scanned over 0 .. the
largest drive force in the logs (above it nothing moves) and refined by Brent inside the
best scan point's bracket (a profile); the other parameters are scanned on that profile
(torque scale on a log grid, start / 10 .. start * 10, plus an affine seed for it) and
refined the same way (Brent, or Nelder-Mead for two): tune_search.py. The start is always
evaluated, and a fit worse than it is never returned. Intervals: tune_interval.py; the
turning parameters (track width factor from the heading, turning resistance as a fitted
parameter): tune_turning.py. References are taken along the path: VO as the methods see
it (`vo_along`), planar truth by its own path length (`Truth.along_path_m`).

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
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.special import stdtrit

from slipcli.choices import TuneReference
from slipcli.data import Aligned
from slipcli.errors import ConfigError, LogFormatError
from slipcli.estimation.planar import heading_of, vo_along_track
from slipcli.estimation.run import Method, build_problem, observe, wheel_odometry
from slipcli.estimation.sre import integrate_fast
from slipcli.evaluation.tune_interval import covariance, separability
from slipcli.evaluation.tune_search import (  # noqa: F401 (re-exported)
    FDR,
    MAX_CORRELATION,
    SCALE,
    SEARCH_XATOL,
    SPEED,
    TURN,
    UNITS,
    _bound_notes,
    _flat_notes,
    _Search,
    _valley_notes,
    error_surface,
)
from slipcli.evaluation.tune_turning import turn_force_per_coeff
from slipcli.robot import Robot

TRUTH_STRIDE = 10  # truth points used: every 10th sample (100 Hz at 1 kHz)
MIN_SENSITIVITY_M_PER_N = 1e-3


def robot_with(robot: Robot, params: dict[str, float]) -> Robot:
    """`robot` with the values of `params` (fdr_n, speed_coeff_ns_per_m, torque_scale,
    turning_resistance_ns_per_rad)."""
    plant = robot.plant
    plant = dataclasses.replace(
        plant,
        driving_resistance_n=params.get(FDR, plant.driving_resistance_n),
        driving_resistance_speed_ns_per_m=params.get(
            SPEED, plant.driving_resistance_speed_ns_per_m
        ),
        torque_scale=params.get(SCALE, plant.torque_scale),
        turning_resistance_ns_per_rad=params.get(TURN, plant.turning_resistance_ns_per_rad),
    )
    return dataclasses.replace(robot, plant=plant)


class _Integrated:
    """Estimations A and B: the observer runs once per torque scale (it does not depend on
    F_dr), then only the compiled integrator per F_dr."""

    def __init__(self, aligned: Aligned, robot: Robot, method: Method):
        self.aligned, self.robot, self.method = aligned, robot, method
        self.cache: dict[float, object] = {}
        self.speed0 = robot.plant.driving_resistance_speed_ns_per_m
        self.turn0 = robot.plant.turning_resistance_ns_per_rad
        self._turn: np.ndarray | None = None

    def turn_force(self) -> np.ndarray:
        """d(force sum)/dc of the turning resistance (tune_turning.turn_force_per_coeff)."""
        if self._turn is None:
            self._turn = turn_force_per_coeff(self.aligned, self.robot, self.method)
        return self._turn

    def top_yaw_rate_rad_s(self) -> float:
        """The turning term's top yaw rate (99th percentile of |Omega|: the gyro's, else the
        wheels' Omega_w; estimation.turning)."""
        return float(np.percentile(np.abs(self.turn_force()), 99))

    def problem(self, scale: float):
        if scale not in self.cache:
            if len(self.cache) >= 2:
                self.cache.pop(next(iter(self.cache)))
            robot = robot_with(self.robot, {SCALE: scale})
            self.cache[scale] = build_problem(self.aligned, robot, self.method)
        return self.cache[scale]

    def __call__(self, params: dict[str, float]):
        base = self.problem(params.get(SCALE, self.robot.plant.torque_scale))
        force = base.force_sum_n
        if TURN in params:  # build_problem took off turn0 |Omega| sgn V_w already
            force = force + (params[TURN] - self.turn0) * self.turn_force()
        p = dataclasses.replace(
            base,
            force_sum_n=force,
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
    reference: TuneReference | None,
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
            " itself as a state from the VO poses, and the robot file's driving_resistance_n"
            " is only its prior mean (it also scales the noise levels fitted per log), so its"
            " error is not a function of that value with a minimum at the true F_dr"
            " (measured on a 60 s 14 N run: not monotone, lowest at 24 N); tune with"
            " --method B, whose F_dr_hat starts from the robot file's value"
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
        along = truth.along_path_m()  # a planar truth's distance along its path
        ok = np.isfinite(along)
        ref = np.interp(t[index], truth.time_s[ok], along[ok])
        ref = ref - np.interp(t[k0], truth.time_s[ok], along[ok]) + problem.x0_m
        times, kind = t[index], "absolute"
    else:
        keep = (vo.time_s >= t[k0]) & (vo.time_s <= t[-1])
        index = np.clip(np.searchsorted(t, vo.time_s[keep]), 0, t.size - 1)
        ref = vo_along(aligned, robot, method)[keep]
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


def vo_along(aligned: Aligned, robot: Robot, method: Method) -> np.ndarray:
    """VO along the path as `method`'s estimate sees it (`Estimate.vo_along_m`): each VO
    increment on the wheels' dead-reckoned path over its interval, on the heading of that
    method (VO yaw fused for B, wheels and gyro only for A); not the first pose's direction,
    which is wrong as soon as the robot turns. aligned: the log; robot: its plant and heading.
    """
    left, right = observe(aligned, robot)
    speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
    heading = heading_of(aligned, robot, *speeds, fused_vo=method is not Method.A, smooth=False)
    _, x_wo = wheel_odometry(aligned, left, right)
    return vo_along_track(aligned.vo, aligned.time_s, x_wo, heading.yaw_rad)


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
    dof: int = 0  # the interval's Student-t degrees of freedom (blocks - parameters)
    separability: np.ndarray | None = None  # the force balance's correlation (refusals)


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
    apart = separability(runs, jacs) if best.size > 1 else None
    if apart is not None:
        _check_separable(runs, names, apart)
    half = stdtrit(dof, 0.975) * sd if dof >= 1 else np.full(best.size, np.nan)
    # plus where the search stops: Brent locates the optimum to SEARCH_XATOL (relative; F_dr
    # at least 1e-4 N). With experiments/interval2-observer-phase.patch a constant-F_dr fit
    # of F_dr alone was that exact (median error 0.009 %, intervals from 0.005 %), and the
    # intervals missed by less than that (13.99969 N the top for a true 14: 4 of 40 runs)
    half = half + SEARCH_XATOL * np.maximum(np.abs(best), np.eye(1, best.size)[0])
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
        dof=int(dof),
        separability=apart,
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
