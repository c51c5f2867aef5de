"""`estimate(aligned, robot, method)`: Estimation A, B, kalman or smoothed on aligned arrays.

A: driving-force observer + slip ratio estimator with a constant F_dr_hat (Fig. 5).
B: A plus the instantaneous speed observer fed by VO poses at their actual times.
kalman: the same observer's sum F_x_hat driving eq. (2) in a Kalman filter of (x, V, F_dr)
with wheel speed, zero-velocity and VO updates (kalman.py); smoothed: its RTS smoother.
Wheel odometry (x_wo = (r/G) mean angle) is computed alongside as the baseline.

The observer, the integrator and the slip ratios are compiled loops (numba, cached on disk
after the first run), run one after the other: running the two wheels (and wheel odometry)
on threads saved under 1 % of an end-to-end run (README "Speed"), so they do not.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slipcli.choices import StartMode
from slipcli.data import Aligned, VoTrack
from slipcli.errors import LogFormatError, NoVoError
from slipcli.estimation.compiled import compiled
from slipcli.estimation.dfo import (
    WheelSignals,
    driving_force,
    driving_force_reference,
    encoder_quantum_rad,
    still_speed_mps,
)
from slipcli.estimation.fusion import NO_SLIP_PRIOR_STD, fuse, vo_std_guess
from slipcli.estimation.heading import HeadingResult
from slipcli.estimation.iso import NOISE_WINDOW
from slipcli.estimation.kalman import Model
from slipcli.estimation.kalman_imu import imu_noise_guess, imu_on_grid
from slipcli.estimation.methods import Method
from slipcli.estimation.planar import Planar, heading_of, planar_layer, vo_along_track
from slipcli.estimation.reference import integrate_reference
from slipcli.estimation.sre import MotionProblem, MotionResult, integrate_fast, slip_ratio
from slipcli.estimation.turning import turn_rate_rad_s
from slipcli.estimation.vo_clock import VoClock, vo_time_offset
from slipcli.robot import Robot

ZUPT_MIN_MPS = 1e-3  # kalman/smoothed: wheels slower than this count as still (see below)


@dataclass(frozen=True)
class Estimate:
    """Estimator outputs on the aligned time base, plus the wheel-odometry baseline."""

    method: Method
    time_s: np.ndarray
    x_m: np.ndarray
    v_mps: np.ndarray
    slip_l: np.ndarray
    slip_r: np.ndarray
    fdr_n: np.ndarray
    moving: np.ndarray
    x_wo_m: np.ndarray
    v_wo_mps: np.ndarray
    force_sum_n: np.ndarray
    start_index: int
    update_time_s: np.ndarray
    update_dx_m: np.ndarray
    update_fdr_n: np.ndarray
    update_full: np.ndarray
    fdr0_n: float
    x_std_m: np.ndarray | None = None  # 1-sigma, kalman and smoothed only
    v_std_mps: np.ndarray | None = None
    noise: dict[str, float] = field(default_factory=dict)  # noise levels used (kalman)
    planar: Planar | None = None  # x, y, yaw (estimation.planar)
    # vo_along_m's results by VO track: a planar one dead-reckons the whole log (0.1 s on an
    # hour) and the report asks for the same track five times; not copied by replace()
    _vo_along: list[tuple[VoTrack, np.ndarray]] = field(
        default_factory=list, init=False, repr=False, compare=False
    )

    def vo_along_m(self, vo: VoTrack) -> np.ndarray:
        """`vo` along the path as the longitudinal methods see it, 0 at its first pose: on
        the estimated heading when the estimate is planar (estimation.planar.vo_along_track),
        else projected on the first pose's direction."""
        if self.planar is None:
            return vo.along_track_m()
        for seen, along in self._vo_along:
            if seen is vo:
                return along.copy()
        along = vo_along_track(vo, self.time_s, self.x_wo_m, self.planar.yaw_rad)
        self._vo_along.append((vo, along))
        return along.copy()

    def to_pandas(self) -> Any:
        """The estimate as a pandas DataFrame, one row per estimator step, named as in
        trajectory.csv: t [s], x [m], v [m/s], slip_l, slip_r [-], fdr [N], x_wo [m], v_wo
        [m/s], moving [bool]; for a planar estimate x, y [m], yaw [rad] are the planar pose
        and s [m] the distance along the path (x otherwise). Raw values; trajectory.csv
        holds them rounded to 1e-6 (pandas is imported only here)."""
        import pandas as pd

        cols = {
            "t": self.time_s,
            "x": self.x_m,
            "v": self.v_mps,
            "slip_l": self.slip_l,
            "slip_r": self.slip_r,
            "fdr": self.fdr_n,
            "x_wo": self.x_wo_m,
            "v_wo": self.v_wo_mps,
            "moving": self.moving,
        }
        if self.planar is not None:
            cols.update(x=self.planar.x_m, y=self.planar.y_m, yaw=self.planar.yaw_rad, s=self.x_m)
        return pd.DataFrame(cols)

    def plot(self, ax: Any = None) -> Any:
        """Distance along the path [m] over time [s], estimate and wheel odometry, on `ax`
        (a matplotlib Axes; a new Agg figure's when None, pyplot is never imported); returns
        the Axes. The report's figures are in slipcli.report.plots."""
        if ax is None:
            from matplotlib.figure import Figure

            ax = Figure(figsize=(8, 3)).subplots()
        ax.plot(self.time_s, self.x_m, label=f"estimate ({self.method.value})")
        ax.plot(self.time_s, self.x_wo_m, label="wheel odometry", alpha=0.7)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("x [m]")
        ax.legend(loc="best")
        return ax


def default_method(aligned: Aligned) -> Method:
    """B when the log `aligned` has VO poses, else A."""
    return Method.B if aligned.vo is not None and aligned.vo.time_s.size >= 2 else Method.A


def _start(v_wo0: float, v_wo: np.ndarray, robot: Robot, source: str) -> tuple[int, float]:
    """(start index, V_hat there) by `estimator.start`; v_wo0 is the wheel speed at sample 0."""
    est = robot.estimator
    mode: StartMode = est.start
    if mode == "auto":
        mode = "rest" if abs(v_wo0) < est.epsilon_mps else "moving"
    if mode == "rest":
        return 0, 0.0
    if mode == "moving":
        return 0, v_wo0
    reached = np.flatnonzero(np.abs(v_wo) >= est.start_wheel_speed_mps)
    if reached.size == 0:
        raise LogFormatError(
            f"{source}: wheel speed never reaches estimator.start_wheel_speed_mps ="
            f" {est.start_wheel_speed_mps:g} m/s (max {np.max(np.abs(v_wo)):.3g} m/s)"
        )
    k0 = int(reached[0])
    return k0, float(v_wo[k0])


def observe(
    aligned: Aligned, robot: Robot, *, reference: bool = False
) -> tuple[WheelSignals, WheelSignals]:
    """The driving force observer (Fig. 4) on both wheels of `aligned`.

    The still threshold comes from the encoder's resolution (dfo.still_speed_mps), the
    creep band from the robot file's plant.coulomb_creep_rad_s. `reference` runs the
    literal per-sample loop instead of the compiled one.
    """
    observer = driving_force_reference if reference else driving_force
    dt, tau = aligned.dt_s, aligned.filter_tau_s
    counts_quantum = 0.0
    if robot.log.encoder_input == "counts":
        counts_quantum = 2 * np.pi / robot.log.counts_per_rev
        if robot.log.encoder_side == "wheel":
            counts_quantum *= robot.plant.gear_ratio
    quantum = encoder_quantum_rad((aligned.angle_l_rad, aligned.angle_r_rad), counts_quantum)
    still = still_speed_mps(quantum, tau, robot.plant.r_over_g_m)
    creep = robot.plant.coulomb_creep_rad_s * robot.plant.r_over_g_m  # dfo: the creep band
    wheels = (
        (aligned.torque_l_nm, aligned.angle_l_rad),
        (aligned.torque_r_nm, aligned.angle_r_rad),
    )
    left, right = (
        observer(torque * robot.plant.torque_scale, angle, dt, tau, robot.plant, still, creep)
        for torque, angle in wheels
    )
    return left, right


def wheel_odometry(
    aligned: Aligned, left: WheelSignals, right: WheelSignals
) -> tuple[np.ndarray, np.ndarray]:
    """(v_wo, x_wo): the mean wheel speed [m/s] and (r/G) times the mean angle change [m],
    eq. (3), on `aligned`'s time base from the observer's `left` and `right` wheels.
    """
    angle_l, angle_r = aligned.angle_l_rad, aligned.angle_r_rad
    v_wo, x_wo = np.empty(aligned.n), np.empty(aligned.n)
    _wheel_odometry(np.ascontiguousarray(left.wheel_speed_mps, dtype=float),
                    np.ascontiguousarray(right.wheel_speed_mps, dtype=float),
                    np.ascontiguousarray(angle_l, dtype=float),
                    np.ascontiguousarray(angle_r, dtype=float),
                    float(angle_l[0] + angle_r[0]), 0.5 * left.r_over_g_m, v_wo, x_wo)  # fmt: skip
    return v_wo, x_wo


@compiled
def _wheel_odometry(v_l, v_r, angle_l, angle_r, angle0, scale, v_wo, x_wo):
    """wheel_odometry's loop: v_wo = (v_l + v_r) 0.5, x_wo = ((angle_l + angle_r) - angle0)
    scale, in one pass."""
    for k in range(v_l.shape[0]):
        v_wo[k] = (v_l[k] + v_r[k]) * 0.5
        x_wo[k] = (angle_l[k] + angle_r[k] - angle0) * scale


@compiled
def _still(v_l, v_r, floor_l, floor_r, out):
    """Both wheels still: |v_l| <= floor_l and |v_r| <= floor_r, per sample."""
    for k in range(v_l.shape[0]):
        out[k] = abs(v_l[k]) <= floor_l and abs(v_r[k]) <= floor_r


def _vo_along(aligned: Aligned, x_wo: np.ndarray, heading: HeadingResult) -> np.ndarray:
    """VO positions along the path for B (estimation.planar.vo_along_track) on `heading`, from
    wheel odometry `x_wo`."""
    return vo_along_track(aligned.vo, aligned.time_s, x_wo, heading.yaw_rad)


def build_problem(
    aligned: Aligned,
    robot: Robot,
    method: Method,
    wheels: tuple[WheelSignals, WheelSignals] | None = None,
    heading: HeadingResult | None = None,
    odometry: tuple[np.ndarray, np.ndarray] | None = None,
) -> MotionProblem:
    """Set up the integration from the observer's outputs (run here unless given); B's VO
    along the path uses `heading` (the causal one of estimation.planar, made here unless
    given).

    aligned: the log; robot: plant and estimator settings; method: A or B (B adds the VO
    poses); wheels: the observer's (left, right) outputs, or None to run it here;
    odometry: `wheel_odometry`'s (v_wo [m/s], x_wo [m]) of those wheels, or None for here.
    """
    plant, est = robot.plant, robot.estimator
    left, right = observe(aligned, robot) if wheels is None else wheels
    v_wo, x_wo = wheel_odometry(aligned, left, right) if odometry is None else odometry
    c = plant.r_over_g_m
    v_wo0 = 0.5 * float(left.wheel_speed_mps[0] + right.wheel_speed_mps[0])
    k0, v0 = _start(v_wo0, v_wo, robot, aligned.source)
    angle_l, angle_r = aligned.angle_l_rad, aligned.angle_r_rad
    x0 = 0.5 * c * float(angle_l[k0] + angle_r[k0] - angle_l[0] - angle_r[0])
    t, dt = aligned.time_s, aligned.dt_s
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    vo_index, vo_weight, vo_time, vo_x = empty_i, empty_f, empty_f, empty_f
    vo_std = None
    if method is Method.B:
        vo = aligned.vo
        if vo is None or vo.time_s.size < 2:
            raise NoVoError(
                f"{aligned.source}: method B needs VO poses and the log has"
                f" {0 if vo is None else vo.time_s.size}; use --method A"
            )
        if heading is None:
            speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
            heading = heading_of(aligned, robot, *speeds, fused_vo=True, smooth=False)
        along = _vo_along(aligned, x_wo, heading)
        keep = (vo.time_s >= t[k0]) & (vo.time_s <= t[-1])
        vo_time, vo_x = vo.time_s[keep], along[keep]
        if vo_time.size < 2:
            raise LogFormatError(
                f"{aligned.source}: fewer than 2 VO poses inside the estimated span"
                f" {t[k0]:.6g}..{t[-1]:.6g} s; use --method A"
            )
        vo_x = vo_x - vo_x[0]
        vo_index = np.searchsorted(t, vo_time, side="left").astype(np.int64)
        vo_weight = np.where(vo_index > 0, (vo_time - t[np.maximum(vo_index - 1, 0)]) / dt, 1.0)
        vo_std = _vo_std(robot, vo, keep, vo_x, np.interp(vo_time, t, x_wo))
    force_sum = left.force_n + right.force_n
    c_turn = plant.turning_resistance_ns_per_rad
    if c_turn > 0:  # F_dr + c |Omega|: the turning part moved to the force side of eq. (2)
        speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
        if heading is None and aligned.imu is not None:  # the gyro's bias (estimation.turning)
            heading = heading_of(aligned, robot, *speeds, fused_vo=method is Method.B, smooth=False)
        force_sum = force_sum - c_turn * turn_rate_rad_s(aligned, robot, *speeds, heading)
    return MotionProblem(
        dt_s=dt,
        mass_kg=plant.mass_kg,
        epsilon_mps=est.epsilon_mps,
        r_over_g_m=c,
        gamma_1=est.gamma_1,
        gamma_2=est.gamma_2,
        force_sum_n=force_sum,
        omega_l_rad_s=left.omega_rad_s,
        omega_r_rad_s=right.omega_rad_s,
        omega_dot_l_rad_s2=left.omega_dot_rad_s2,
        omega_dot_r_rad_s2=right.omega_dot_rad_s2,
        start_index=k0,
        v0_mps=v0,
        x0_m=x0,
        fdr0_n=plant.driving_resistance_n,
        fdr_speed_ns_per_m=plant.driving_resistance_speed_ns_per_m,
        vo_index=vo_index,
        vo_weight=vo_weight,
        vo_time_s=vo_time,
        vo_x_m=vo_x,
        wheel_speed_mps=v_wo,  # 0.5 (V_w,l + V_w,r)
        still_mps=left.still_mps,
        vo_std_m=vo_std,
    )


def _vo_std(
    robot: Robot, vo: VoTrack, keep: np.ndarray, vo_x: np.ndarray, x_wo_at_vo: np.ndarray
) -> np.ndarray:
    """B's VO noise per pose [m] (iso.vo_shares): the robot file's noise.vo_std_m when set;
    else each pose's message covariance; where a pose has none, the scatter of the second
    differences of VO minus wheel odometry (fusion.vo_std_guess, the kalman fit's start),
    the wheels scaled by their least-squares ratio to VO there (a steady slip's share of
    the scatter), from at least NOISE_WINDOW of them, else 0 (VO taken as exact: the
    paper's observer). `keep`: the poses B uses, `vo_x` their positions along the path,
    `x_wo_at_vo` wheel odometry at their times."""
    setting = robot.noise.vo_std_m
    if setting != "auto":
        return np.full(vo_x.size, float(setting))
    guess = 0.0
    if vo_x.size >= NOISE_WINDOW + 2:
        a, b = np.diff(vo_x, 2), np.diff(x_wo_at_vo, 2)
        ratio = float(a @ b / (b @ b)) if b @ b > 0 else 1.0
        guess = vo_std_guess(vo_x, ratio * x_wo_at_vo)
    if vo.std_m is None:
        return np.full(vo_x.size, guess)
    std = np.asarray(vo.std_m, dtype=float)[keep]
    return np.where(np.isfinite(std), std, guess)


def estimate(
    aligned: Aligned, robot: Robot, method: Method | None = None, *, reference: bool = False
) -> Estimate:
    """Run Estimation A, B, kalman or smoothed on the log `aligned` with `robot`'s settings
    (`method` None: B when the log has VO, else A).

    `reference` runs the literal per-sample loops of the observer and the integrator (slow).
    """
    method = default_method(aligned) if method is None else Method(method)
    left, right = observe(aligned, robot, reference=reference)
    speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
    fused, smooth = method is not Method.A, method is Method.SMOOTHED
    heading = heading_of(aligned, robot, *speeds, fused_vo=fused, smooth=smooth)
    kalman = method in (Method.KALMAN, Method.SMOOTHED)
    # kalman / smoothed take the VO poses as measurements of their own, not B's updates
    v_wo, x_wo = wheel_odometry(aligned, left, right)
    problem = build_problem(aligned, robot, Method.A if kalman else method, (left, right), heading,
                            (v_wo, x_wo))  # fmt: skip
    extra: dict[str, Any] = {}
    if kalman:
        result, extra = _fused(aligned, robot, method, problem, left, right, v_wo, x_wo, heading)
    else:
        result = (integrate_reference if reference else integrate_fast)(problem)
    k0, eps = problem.start_index, robot.estimator.epsilon_mps
    v, x, fdr = result.v_mps, result.x_m, result.fdr_n  # fresh arrays: filled in place
    # Before the estimator starts (start = wheel_speed), report wheel odometry.
    v[:k0], x[:k0], fdr[:k0] = v_wo[:k0], x_wo[:k0], problem.fdr0_n
    slip_l = slip_ratio(left.wheel_speed_mps, v, eps)  # no threads: 0.03 s of an hour's 11 s
    slip_r = slip_ratio(right.wheel_speed_mps, v, eps)
    planar = planar_layer(aligned, robot, heading, x, k0, fused_vo=fused, smooth=smooth,
                          along_std_m=extra.get("x_std_m"))  # fmt: skip
    return Estimate(
        method=method,
        time_s=aligned.time_s,
        x_m=x,
        v_mps=v,
        slip_l=slip_l,
        slip_r=slip_r,
        fdr_n=fdr,
        moving=result.moving,
        x_wo_m=x_wo,
        v_wo_mps=v_wo,
        force_sum_n=problem.force_sum_n,
        start_index=k0,
        update_time_s=result.update_time_s,
        update_dx_m=result.update_dx_m,
        update_fdr_n=result.update_fdr_n,
        update_full=result.update_full,
        fdr0_n=problem.fdr0_n,
        planar=planar,
        **extra,
    )


def _fused(
    aligned: Aligned,
    robot: Robot,
    method: Method,
    problem: MotionProblem,
    left: WheelSignals,
    right: WheelSignals,
    v_wo: np.ndarray,
    x_wo: np.ndarray,
    heading: HeadingResult,
) -> tuple[MotionResult, dict[str, Any]]:
    """kalman / smoothed: the filter of kalman.py driven by this observer's outputs, as the
    integrator's result plus the Estimate fields only they fill (x_std_m, v_std_mps, noise)."""
    plant, est = robot.plant, robot.estimator
    # Zero-velocity update where both wheels are still: the observer's encoder-resolution
    # threshold, but never below ZUPT_MIN_MPS (creep that slow moves the body < 1 mm/s).
    floor_l, floor_r = max(left.still_mps, ZUPT_MIN_MPS), max(right.still_mps, ZUPT_MIN_MPS)
    still = np.empty(aligned.n, dtype=np.bool_)
    _still(left.wheel_speed_mps, right.wheel_speed_mps, float(floor_l), float(floor_r), still)
    vo = aligned.vo
    vo_t, vo_x, vo_std = np.zeros(0), np.zeros(0), None
    if vo is not None and vo.time_s.size >= 2:
        vo_t, vo_std = vo.time_s, vo.std_m
        vo_x = vo_along_track(vo, aligned.time_s, x_wo, heading.yaw_rad)  # as _vo_along
    fdr0 = problem.fdr0_n
    # The resistance as the force observer shows it, not the robot file's (which may be far
    # off): the mean driving force while the wheels turn (starts and stops cancel, eq. (2)).
    turning = ~still
    fdr_log = (
        float(np.mean(np.sign(v_wo[turning]) * problem.force_sum_n[turning]))
        if turning.any()
        else fdr0
    )
    clock = _vo_clock(robot, aligned.time_s, x_wo, vo_t, vo_x, fdr_log)
    model = Model(
        mass_kg=plant.mass_kg,
        x0_m=problem.x0_m,
        v0_mps=problem.v0_mps,
        fdr0_n=fdr0,
        v0_std_mps=1e-3 if problem.v0_mps == 0 else 0.05 * abs(problem.v0_mps) + 0.01,
        fdr0_std_n=max(0.3 * fdr0, 0.01 * plant.mass_kg * 9.81),
        slip0_std=NO_SLIP_PRIOR_STD,  # fusion: from VO against the wheels where it can
        rest_speed_mps=est.epsilon_mps,
        vo_offset_s=clock.offset_s,
    )
    k0 = problem.start_index
    imu = imu_on_grid(aligned.time_s, aligned.imu)  # the IMU's dV/dt (kalman_imu), or None
    imu_start = np.inf if imu is None else imu_noise_guess(aligned.imu, aligned.time_s, still)
    fused = fuse(aligned.time_s, aligned.dt_s, k0, problem.force_sum_n, v_wo, still, model,
                 vo_t, vo_x, vo_std, robot.noise, smoothed=method is Method.SMOOTHED,
                 imu_mps2=imu, imu_noise_guess=imu_start)  # fmt: skip
    tr = fused.traj
    result = MotionResult(
        v_mps=tr.v_mps,
        x_m=tr.x_m,
        fdr_n=tr.fdr_n,
        moving=~tr.rest,
        update_time_s=fused.update_time_s,
        update_dx_m=fused.update_dx_m,
        update_fdr_n=fused.update_fdr_n,
        update_full=np.ones(fused.update_time_s.size, dtype=bool),
    )
    noise = {**fused.noise, "vo_delay_s": clock.offset_s}
    return result, {"x_std_m": tr.x_std_m, "v_std_mps": tr.v_std_mps, "noise": noise}


def _vo_clock(
    robot: Robot, time_s: np.ndarray, x_wo: np.ndarray, vo_t: np.ndarray, vo_x: np.ndarray,
    fdr_n: float,
) -> VoClock:  # fmt: skip
    """VO's stamps behind the wheels' clock: the robot file's noise.vo_delay_s when set,
    else estimated from the log (vo_clock.vo_time_offset; 0 where it cannot tell); fdr_n:
    the resistance [N] the traction slip's share is scaled by."""
    setting = robot.noise.vo_delay_s
    if setting != "auto":
        return VoClock(float(setting), np.nan, np.nan, "robot file")
    if vo_t.size < 2:
        return VoClock(0.0, np.nan, np.nan, "few poses")
    std = vo_std_guess(vo_x, np.interp(vo_t, time_s, x_wo))
    return vo_time_offset(time_s, x_wo, vo_t, vo_x, std, robot.plant.mass_kg, fdr_n)


def load_kernels() -> None:
    """Compile the estimator's loops (the first run after install, about 15 s of CPU) or load
    them from numba's cache (about 0.5 s), in this process, by estimating B and smoothed on
    a 20-sample input (numba needs arguments of the real types to compile for).

    `slipcli batch` does it before starting its worker processes, so that they inherit them
    rather than all compiling at once: on a cold cache a 2-job batch of the sample logs took
    43 s (20 s CPU) with it and 95 s (40 s CPU) without; on a warm cache the same either way.
    """
    t = np.arange(20) * 1e-3
    ramp = np.linspace(0.0, 1.0, t.size)
    vo = VoTrack(t[[5, 15]], ramp[[5, 15]], np.zeros(2), np.zeros(2))
    for method in (Method.B, Method.SMOOTHED):
        estimate(Aligned("warm-up", t, 1e-3, ramp, ramp, ramp, ramp, vo), Robot(), method)
