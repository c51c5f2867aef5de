"""Noise levels for the `kalman` filter and the wheel-speed + VO baselines, and the runner
that turns aligned arrays into a fused trajectory. Numpy only; no files.

Every level is a robot-file number or "auto". Auto levels are fitted per log by maximising
the likelihood of the VO innovations (the filter's prediction of each VO pose against the
pose, `kalman.neg_log_likelihood`) with a log-normal prior around scale-free guesses
taken from the log itself (VO minus wheel odometry scatter for the VO noise, how fast they
part for the slip walk, wheel-speed scatter, force scatter / M, F_dr_hat), so a 3 kg car
and a 300 kg rover start in the right decade: a coordinate search over log-levels.
The VO noise's prior is tighter (0.3 decades): the innovation likelihood alone is nearly
flat in it (a VO noise of 26 um and one of 8 mm fitted a 10 mm-noise run about equally).
Levels are fitted on the log's start up to its TUNE_POSES-th VO pose (at least
TUNE_MIN_S), then the whole log is filtered with them: each evaluation is a fast pass, but
an hour has 180 000 segments. With fewer than 3 VO measurements the guesses are used.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from slipcli.estimation.kalman import (
    SEGMENT_S,
    TUNE_MIN_S,
    TUNE_POSES,
    Levels,
    Model,
    Segments,
    forward,
    make_segments,
    neg_log_likelihood,
)
from slipcli.estimation.rts import Trajectory, rebuild
from slipcli.robot import NoiseSettings

# Prior spread of each fitted level around its guess, in decades (a log-normal prior: with
# few VO poses the likelihood alone over-fits; with many it dominates).
PRIOR_DECADES = {"vo_std_m": 0.3}
PRIOR_DEFAULT_DECADES = 1.0
NO_SLIP_PRIOR_STD = 0.01  # the slip ratio's prior std where VO cannot tell it: lean on the wheels
SLIP_START_SHARE = 0.2  # the share of the log's slip ratio by which the start's may differ
SLIP_PRIOR_FLOOR = 0.001  # the slip ratio prior's least std (1 mm a metre; 0.002 let 20 mm VO
# noise pull kalman 3 mm off the wheels on concrete, own-paper-con-2Hz-20mm 3.2 -> 2.1 mm)
SLIP_SIGNIFICANCE = 3.0  # a fitted slip counts only by what exceeds this many standard errors
# (a 2-se VO noise draw passed as slip with 1: 0.0041 +- 0.004 for a true 0.0016, seed 952)
SLIP_TIME_S = 10.0  # the time over which the slip ratio is taken to change by its size


def _slip_walk_guess(
    t_vo: np.ndarray, vo_minus_wheels: np.ndarray, vo_std: float, speed_scale: float
) -> float:
    """A start for the slip ratio's walk from how fast VO and wheel odometry part: the slip
    velocity's size (the RMS rate of VO minus wheel odometry, less VO noise's share) over
    the speed scale, over sqrt(SLIP_TIME_S); kept within 4e-4 and 0.03 per sqrt(s), and the
    lower bound where that rate is within twice what VO noise alone gives."""
    low, high = 4e-4, 0.03
    if t_vo.size < 2:
        return high
    lag = int(np.clip(round(SLIP_TIME_S / 2 / max(np.median(np.diff(t_vo)), 1e-3)), 1,
                      t_vo.size - 1))  # poses about 5 s apart: slip shows over noise  # fmt: skip
    dt = np.maximum(t_vo[lag:] - t_vo[:-lag], 1e-3)
    rate2 = float(np.median(((vo_minus_wheels[lag:] - vo_minus_wheels[:-lag]) / dt) ** 2))
    noise2 = float(np.median(2.0 * vo_std**2 / dt**2))
    if rate2 < 4.0 * noise2:
        return low  # VO and the wheels part no faster than VO noise explains: no slip seen
    slip_rate = np.sqrt(rate2 - noise2) / speed_scale
    return float(np.clip(slip_rate / np.sqrt(SLIP_TIME_S), low, high))


def _objective(seg: Segments, model: Model, lv: Levels, start: Levels, free: tuple) -> float:
    """-2 log posterior: VO-innovation likelihood plus the log-normal prior of each level."""
    penalty = 0.0
    for name in free:
        spread = PRIOR_DECADES.get(name, PRIOR_DEFAULT_DECADES) * np.log(10.0)
        penalty += (np.log(getattr(lv, name) / getattr(start, name)) / spread) ** 2
    return neg_log_likelihood(seg, model, lv) + penalty


# Fewest VO poses used as measurements (not the anchor) on the tuning stretch for a fit; with
# fewer the guesses are used, and an IMU whose level is auto is left out (fuse).
MIN_FIT_POSES = 3


def fit_levels(
    seg: Segments, model: Model, start: Levels, free: tuple[str, ...]
) -> tuple[Levels, float]:
    """Levels maximising the posterior of the VO innovations (`_objective`): a coordinate
    search over the log of each free level (steps of 10x, 3.2x, 1.8x, 1.3x), the others
    held, each within four decades of its start. The order matters (a greedy search): the
    VO noise goes last, else a large VO noise is the first "explanation" of any drift.

    seg: the tuning stretch's segments; model: the filter's fixed part; start: the levels
    to start from; free: the names of the Levels fields to fit, in search order.
    """
    best = start
    best_nll = _objective(seg, model, best, start, free)
    if not free or int(np.sum(seg.vo_kind == 2)) < MIN_FIT_POSES:
        return best, best_nll
    for step in (10.0, 10**0.5, 10**0.25, 10**0.125):
        for name in free:
            for factor in (step, 1.0 / step):
                moved = False
                for _ in range(4):
                    value = getattr(best, name) * factor
                    if not 1e-4 <= value / getattr(start, name) <= 1e4:
                        break  # at most four decades from the guess
                    trial = Levels(**{**best.__dict__, name: value})
                    nll = _objective(seg, model, trial, start, free)
                    if not nll < best_nll:
                        break
                    best, best_nll, moved = trial, nll, True
                if moved:
                    break
    return best, best_nll


def slip_prior(seg: Segments, vo_std_m: float) -> tuple[float, float]:
    """(mean, std) of the slip ratio's prior from the log: VO against wheel odometry at
    the VO poses, x_vo = a + (1 - lambda) x_wheels by least squares, with the slope's
    standard error se (the residual scatter, at least vo_std_m, over the distance's
    spread). Shrunk towards no slip by what VO can show (empirical Bayes: a slip of spread
    tau^2 = max(lambda^2 - (SLIP_SIGNIFICANCE se)^2, 0) seen through noise se, weight
    w = tau^2 / (tau^2 + se^2); one fitted number cannot tell its own spread, so only what
    exceeds SLIP_SIGNIFICANCE se counts as slip): mean w lambda, std SLIP_START_SHARE
    |w lambda| (the start's slip may differ from the log's) + sqrt(w) se + SLIP_PRIOR_FLOOR.
    So where VO cannot show slip above its noise the wheels are trusted (on concrete with
    20 mm VO a fitted 0.005 +- 0.009 had taken 8 mm from VO noise against a true 0.0015).
    seg: the segments (kalman.make_segments).
    """
    at = seg.vo_kind > 0
    wheel_x = np.cumsum(np.concatenate([[0.0], seg.wheel_end * seg.length_s]))[at]
    vo_z = seg.vo_z[at]
    spread = float(np.sqrt(np.sum((wheel_x - wheel_x.mean()) ** 2))) if wheel_x.size else 0.0
    if wheel_x.size < 3 or spread < 10 * vo_std_m:
        return 0.0, NO_SLIP_PRIOR_STD
    gain = float(np.sum((wheel_x - wheel_x.mean()) * (vo_z - vo_z.mean()))) / spread**2
    lam = float(np.clip(1.0 - gain, -0.5, 0.5))
    resid = vo_z - vo_z.mean() - gain * (wheel_x - wheel_x.mean())
    scatter = max(float(np.sqrt(np.sum(resid**2) / (wheel_x.size - 2))), vo_std_m)
    se = scatter / spread
    tau2 = max(lam * lam - (SLIP_SIGNIFICANCE * se) ** 2, 0.0)
    w = tau2 / (tau2 + se * se)
    return w * lam, SLIP_START_SHARE * abs(w * lam) + np.sqrt(w) * se + SLIP_PRIOR_FLOOR


FRAME_POSES = 5  # VO's frame offset is taken from the median over this many first poses


def frame_prior(
    seg: Segments, slip0: float, slip0_std: float, vo_std_m: float, ahead_s: float = 0.0
) -> tuple[float, float]:
    """(mean, std) [m] of VO's frame offset o relative to the start position, so that no
    single pose sets it: the median, over the first FRAME_POSES poses taken while the
    wheels' slip uncertainty (slip0_std x distance) is within VO noise (vo_std_m), of wheel
    odometry scaled by (1 - slip0) minus the pose (o = x - z); std 1.25 x their robust
    scatter (at least vo_std_m) over sqrt(count). (0, 0) with fewer than 3 such poses:
    o is then anchored by the first pose (a diffuse prior).

    seg: the segments (kalman.make_segments); slip0 [-], slip0_std [-]: the slip ratio's
    prior mean and std (slip_prior); vo_std_m: VO noise [m]; ahead_s: -d [s], the wheels'
    integrated speed taken at t_vo + ahead_s - back, where the body was when VO saw it
    (kalman.py, the clocks).
    """
    at = np.flatnonzero(seg.vo_kind > 0)[:FRAME_POSES]
    wheel_x = np.cumsum(np.concatenate([[0.0], seg.wheel_end * seg.length_s]))
    speed = np.concatenate([[0.0], seg.wheel_end])
    wheel_at = wheel_x[at] + (ahead_s - seg.vo_back_s[at]) * speed[at]
    far = np.abs(wheel_at) * slip0_std > vo_std_m
    count = int(np.argmax(far)) if far.any() else at.size  # the leading poses near the start
    if count < 3:
        return 0.0, 0.0
    d = (1.0 - slip0) * wheel_at[:count] - seg.vo_z[at[:count]]
    med = float(np.median(d))
    spread = max(1.4826 * float(np.median(np.abs(d - med))), vo_std_m)
    return med, 1.25 * spread / np.sqrt(count)


def _robust_std(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    if values.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def vo_std_guess(vo_z: np.ndarray, wheel_x_at_vo: np.ndarray) -> float:
    """A start for the VO noise: the scatter of second differences of VO minus wheel
    odometry at the VO times (a white error e gives std(second difference) = sqrt(6) e).

    vo_z: VO along-track positions [m]; wheel_x_at_vo: wheel odometry at the same times [m].
    Returns metres.
    """
    r = vo_z - wheel_x_at_vo
    if r.size < 5:
        return 0.01
    return max(_robust_std(r[2:] - 2 * r[1:-1] + r[:-2]) / np.sqrt(6.0), 1e-4)


def resolve(setting: float | str, guess: float) -> tuple[float, bool]:
    """(value, free): a robot-file number `setting` [the level's unit], or for "auto" the
    `guess` [the level's unit] to be fitted."""
    if setting == "auto":
        return float(guess), True
    return float(setting), False


@dataclass(frozen=True)
class Fused:
    """A fused trajectory with the levels used and the VO updates applied."""

    traj: Trajectory
    noise: dict[str, float]
    update_time_s: np.ndarray  # VO poses used as measurements
    update_dx_m: np.ndarray  # estimate minus pose before each update (-innovation)
    update_fdr_n: np.ndarray  # F_dr_hat after each update
    filtered: Trajectory | None = None  # the filter's too, when smoothed with filtered_too


# Robot-file key of each Levels field, for the force-model filter and for the baseline.
KALMAN_KEYS = {
    "vo_std_m": "vo_std_m",
    "accel_mps2_per_rthz": "accel_mps2_per_rthz",
    "fdr_walk_n_per_rts": "fdr_walk_n_per_rts",
    "wheel_speed_std_mps": "wheel_speed_std_mps",
    "slip_gain": "slip_gain",
    "zupt_std_mps": "zupt_std_mps",
    "slip_walk_per_rts": "slip_walk_per_rts",
    "imu_accel_mps2_per_rthz": "imu_accel_mps2_per_rthz",
}
BASELINE_KEYS = {
    "vo_std_m": "vo_std_m",
    "accel_mps2_per_rthz": "baseline_accel_mps2_per_rthz",
    "wheel_speed_std_mps": "baseline_wheel_speed_std_mps",
}


def fuse(
    time_s: np.ndarray,
    dt_s: float,
    start: int,
    force_n: np.ndarray,
    wheel_mps: np.ndarray,
    still: np.ndarray,
    model: Model,
    vo_time_s: np.ndarray,
    vo_x_m: np.ndarray,
    vo_std_m: np.ndarray | None,
    settings: NoiseSettings,
    smoothed: bool,
    filtered_too: bool = False,
    imu_mps2: np.ndarray | None = None,
    imu_noise_guess: float = np.inf,
) -> Fused:
    """Filter (or smooth) one log: levels resolved or fitted, then the whole log run.

    `force_n` is sum F_x_hat (ignored without the force model), `wheel_mps` the mean wheel
    speed, `still` where both wheels are still [bool]; `vo_x_m` along-track, any frame (the
    first pose used is the anchor). Arrays on the uniform fine grid `time_s` of step `dt_s`,
    from sample `start` on; VO at its own times `vo_time_s`, `vo_std_m` per pose 1-sigma or
    None. `model`: the filter's fixed part; `settings`: the robot's `noise` section;
    `smoothed`: run the RTS smoother; `filtered_too`: also return the filter's trajectory;
    `imu_mps2`: the IMU's dV/dt on the grid [m/s^2] (NaN where none; kalman_imu.imu_on_grid)
    or None, `imu_noise_guess` its noise density's start [m/s^2/sqrt(Hz)] (force model only).
    """
    if imu_mps2 is None or not model.force_model:
        imu_mps2, imu_noise_guess = None, np.inf
    imu_off = False  # the log's IMU left out: too few poses to fit its auto level
    n = time_s.size
    keys = KALMAN_KEYS if model.force_model else BASELINE_KEYS
    tune_s = TUNE_MIN_S
    if vo_time_s.size > TUNE_POSES:
        tune_s = max(tune_s, float(vo_time_s[TUNE_POSES] - time_s[0]))
    n_tune = min(n, int(round(tune_s / dt_s)) + 1)
    cut = (lambda a: a[:n_tune]) if n_tune < n else (lambda a: a)
    imu_cut = None if imu_mps2 is None else cut(imu_mps2)
    tune_seg = make_segments(cut(time_s), dt_s, start, cut(force_n), cut(wheel_mps),
                             cut(still), vo_time_s, vo_x_m, vo_std_m, SEGMENT_S,
                             imu_cut)  # fmt: skip
    guess = _guesses(tune_seg, model, time_s, wheel_mps, start, dt_s)
    if imu_mps2 is not None:
        guess["imu_accel_mps2_per_rthz"] = float(imu_noise_guess)
    if model.force_model:
        slip0, slip0_std = slip_prior(tune_seg, guess["vo_std_m"])
        model = dataclasses.replace(model, slip0=slip0, slip0_std=slip0_std)
        offset, offset_std = frame_prior(tune_seg, slip0, slip0_std, guess["vo_std_m"],
                                         -model.vo_offset_s)  # fmt: skip
        if offset_std > 0.0:
            model = dataclasses.replace(model, frame0_m=model.x0_m + offset,
                                        frame0_std_m=offset_std)  # fmt: skip
    if (
        imu_mps2 is not None
        and settings.imu_accel_mps2_per_rthz == "auto"
        and int(np.sum(tune_seg.vo_kind == 2)) < MIN_FIT_POSES
    ):
        # Too few poses to fit the IMU's level: whether it helps cannot be checked, so it is
        # left out (on the 14 s paper run with VO every 5 s, two poses besides the anchor,
        # the IMU at its guessed level raised smoothed's median error from 2.3 to 5.8 mm).
        imu_mps2, imu_off = None, True
        guess["imu_accel_mps2_per_rthz"] = np.inf
        tune_seg = tune_seg._replace(imu_mean=None, imu_sum=None, imu_sum_w=None)  # no IMU
    values, free = {}, []
    for field, default in guess.items():
        key = keys.get(field) if np.isfinite(default) else None  # inf: no IMU
        if key is None:
            values[field] = default
            continue
        setting = getattr(settings, key)
        if field == "vo_std_m" and vo_std_m is not None and setting == "auto":
            setting = float(np.nanmedian(vo_std_m))  # only where a pose lacks one
        values[field], is_free = resolve(setting, default)
        if is_free and field != "zupt_std_mps":
            free.append(field)
    free.sort(key=lambda name: name == "vo_std_m")  # VO noise last: see fit_levels
    levels, _ = fit_levels(tune_seg, model, Levels(**values), tuple(free))
    seg = tune_seg if n_tune == n else make_segments(
        time_s, dt_s, start, force_n, wheel_mps, still, vo_time_s, vo_x_m, vo_std_m, SEGMENT_S,
        imu_mps2,
    )  # fmt: skip
    fp = forward(seg, model, levels)
    traj = rebuild(fp, force_n, dt_s, model, smoothed, n, imu_mps2)
    filtered = None
    if smoothed and filtered_too:
        filtered = rebuild(fp, force_n, dt_s, model, False, n, imu_mps2)
    used = np.flatnonzero(seg.vo_kind > 0)
    noise = {key: getattr(levels, field) for field, key in keys.items()}
    if imu_off:
        noise["imu_accel_mps2_per_rthz"] = np.inf  # reported as "off"
    elif imu_mps2 is None:
        noise.pop("imu_accel_mps2_per_rthz", None)  # no IMU: no level to show
    return Fused(traj, noise, time_s[seg.bounds[used]] - seg.vo_back_s[used],
                 -fp.nu[used], fp.m_f[used, 2], filtered)  # fmt: skip


def _guesses(
    seg: Segments, model: Model, time_s: np.ndarray, wheel_mps: np.ndarray, start: int,
    dt_s: float,
) -> dict[str, float]:  # fmt: skip
    """Scale-free starting levels from the log (see the module docstring)."""
    dv = np.diff(seg.wheel_end)
    wheel_std = max(_robust_std(dv) / np.sqrt(2.0), 1e-4)
    accel_scatter = np.std(np.diff(seg.wheel_end)) / np.sqrt(max(np.median(seg.length_s), dt_s))
    vo_at = seg.vo_kind > 0
    wheel_x = np.cumsum(np.concatenate([[0.0], seg.wheel_end * seg.length_s]))[: vo_at.size]
    vo_std = vo_std_guess(seg.vo_z[vo_at], wheel_x[vo_at])
    has_vo = int(np.sum(seg.vo_kind == 2)) >= 1
    speed_scale = max(float(np.percentile(np.abs(seg.wheel_end), 90)), 0.01)
    t_vo = np.concatenate([[0.0], np.cumsum(seg.length_s)])[vo_at] - seg.vo_back_s[vo_at]
    # The walk is of the slip ratio's changes: VO less wheel odometry scaled by the log's
    # steady slip ratio (slip_prior), whose part is the prior's, not the walk's.
    slip0, _ = slip_prior(seg, vo_std)
    off_line = seg.vo_z[vo_at] - (1.0 - slip0) * wheel_x[vo_at]
    slip_walk = _slip_walk_guess(t_vo, off_line, vo_std, speed_scale)
    force_scale = max(model.fdr0_n, 0.01 * model.mass_kg * 9.81)
    if model.force_model:
        accel = max(0.1 * np.std(seg.mean_u) / model.mass_kg, 1e-3)
        return {
            "vo_std_m": vo_std,
            "accel_mps2_per_rthz": accel,
            "fdr_walk_n_per_rts": 0.02 * force_scale,
            "wheel_speed_std_mps": wheel_std,
            "slip_gain": 2.0,
            "zupt_std_mps": 1e-3,
            # Without VO the slip ratio is unobservable: held nearly constant, so V follows
            # the wheels' changes (and the force model's where the slip gain says so).
            "slip_walk_per_rts": slip_walk if has_vo else 4e-4,
        }
    return {
        "vo_std_m": vo_std,
        "accel_mps2_per_rthz": max(float(accel_scatter), 1e-3),
        "fdr_walk_n_per_rts": 1.0,  # decoupled without the force model
        "wheel_speed_std_mps": wheel_std,
        "slip_gain": 0.0,
        "zupt_std_mps": 1.0,  # unused without the force model
        "slip_walk_per_rts": 1.0,  # no slip state without the force model
    }
