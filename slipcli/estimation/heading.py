"""Heading: a Kalman filter and RTS smoother on [yaw, gyro bias b, wheel-rate scale error c];
numpy and numba, no files.

Sources, all on the estimator's time base:
- the wheels' yaw rate, Omega_w = (V_w,r - V_w,l) / (chi W) (differential-drive kinematics
  with track width W and ICR factor chi; not slip-corrected, see estimation.planar), taken
  from the encoder angles' increments per step, so that it integrates to wheel odometry's
  yaw exactly (the observer's low-passed V_w lags by tau: 0.1 deg RMSE on a square of turns
  in place at 0.4 rad/s, where wheel odometry's own yaw was 0.016 deg off);
- VO yaw at the poses (innovations wrapped to +-pi; the output is continuous, unwrapped);
- a gyro, when the log has one, with a random-walk bias state b.

The wheels' error is mostly a scale error: slip in turns and a wrong chi (a skid-steer's
effective track width) make the body turn at (1 + c) Omega_w with c nearly constant, which
white noise models badly (it either trusts a biased rate or throws the wheels away). So c is
a state, a random walk (density q_c) from a prior of SCALE_PRIOR_STD, seen by VO yaw and the
gyro across turns; on top the wheels have white noise of density S_w = (a + k |Omega_w|)^2
(a: floor, k: per unit of yaw rate, on the observer's smooth V_w). The gyro's density is S_g.

Without a gyro the wheels drive the filter: yaw' = (1 + c) Omega_w with process noise S_w.
With a gyro, the two rates are two measurements of one yaw rate per step, g = Omega + b + e_g
and (1 + c) Omega_w = Omega + e_w. Their inverse-variance mean drives the yaw,

    yaw' = w_g (g - b) + w_w (1 + c) Omega_w,   w_g = S_w / (S_g + S_w),  w_w = 1 - w_g,

with process noise S_g S_w / (S_g + S_w), and their difference measures bias and scale,
g - Omega_w = b + c Omega_w + (e_g - e_w) with R = (S_g + S_w) / T_2; the mean's error and
the difference's are uncorrelated, so the filter is exact. A straight stretch calibrates the
gyro's bias, a turn the wheels' scale, and where the wheels are the better sensor (no slip,
S_w < S_g) the yaw follows them instead of integrating gyro noise. The first VO pose is VO's
frame (its first keyframe), so it sets the yaw exactly.

Noise levels: a, k, S_g, q_c and the VO yaw noise are each a robot-file number or "auto".
Auto levels are fitted per log by maximising the likelihood of the VO yaw innovations of
the causal filter, with a log-normal prior around GUESSES (PRIOR_DECADES; the VO noise's
prior VO_PRIOR_DECADES around the scatter the log shows, vo_yaw_noise_guess: the likelihood
is nearly flat in it; on a 13-pose run it alone gave 0.3 mrad for a true 2 mrad, and the
scatter of so few poses 0.5 mrad, so such runs stay off): a coordinate search over
log-levels on the log's start up to its FIT_POSES-th VO pose, the filter stepping over 20 ms
segments there (estimation.heading_fit; the time base's filter exactly while b and c are
constant within a segment). The output filter and smoother run on the time base. One set of
levels suits no set of robots: a differential drive on concrete had its wheels' yaw 0.016 deg
off over a run, an uncalibrated skid-steer (chi = 1 for a true 1.6) 100 deg. Without VO (or
with fewer than MIN_FIT_POSES poses) the guesses are used.

`smooth=False` is the causal filter (A, B, kalman); `smooth=True` adds the Rauch-Tung-Striebel
backward pass over the whole log (smoothed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slipcli.estimation.heading_fit import segment_filter, segment_sums, segments
from slipcli.estimation.heading_kernel import heading_filter, wheel_density
from slipcli.robot import HeadingSettings

# Starting guesses and prior centres of the auto levels, and the prior's spread in decades.
GUESSES = {
    "wheel_yaw_rate_noise_rad_per_sqrt_s": 2.0e-3,
    "wheel_yaw_rate_error_ratio": 0.05,
    "gyro_noise_rad_per_sqrt_s": 1.0e-3,
    "vo_yaw_noise_rad": 5.0e-3,
    "wheel_yaw_scale_walk_per_sqrt_s": 1.0e-3,
}
SCALE_PRIOR_STD = 0.3  # the wheels' yaw-rate scale error c before any turn is seen
BIAS_PRIOR_STD = 0.02  # the gyro's bias b [rad/s] before the first step
PRIOR_DECADES = 2.0
VO_PRIOR_DECADES = 0.3  # around the VO yaw noise seen in the log (vo_yaw_noise_guess)
STRAIGHT_RAD = 0.05  # an interval between VO poses that turned less: VO noise shows alone
FIT_POSES = 300  # auto levels are fitted on the log's start up to this VO pose
MIN_FIT_POSES = 4  # fewer VO poses: the guesses
STEPS_DECADES = (1.0, 0.5, 0.25, 0.125)


@dataclass(frozen=True)
class HeadingResult:
    yaw_rad: np.ndarray
    yaw_std_rad: np.ndarray
    gyro_bias_rad_s: np.ndarray | None  # None without a gyro
    levels: dict[str, float] = field(default_factory=dict)  # the noise levels used
    wheel_yaw_scale: np.ndarray | None = None  # c: the body's yaw rate is (1 + c) Omega_w


def wheel_yaw_rate(
    v_l_mps: np.ndarray, v_r_mps: np.ndarray, track_width_m: float, factor: float
) -> np.ndarray:
    """Omega_w = (V_w,r - V_w,l) / (chi W): yaw rate of wheels that roll without slip.

    v_l_mps, v_r_mps: the wheels' surface speeds; track_width_m: W;
    factor: chi, the effective track width over W [-].
    """
    return (v_r_mps - v_l_mps) / (factor * track_width_m)


def step_rate(angle_rad: np.ndarray, dt_s: float) -> np.ndarray:
    """The rate [rad/s] over each step k -> k+1 of `angle_rad` on the time base of step dt_s
    (the last step's repeated), so that integrating it step by step gives the angle back
    exactly.
    """
    d = np.diff(np.asarray(angle_rad, dtype=float)) / dt_s
    return np.concatenate((d, d[-1:])) if d.size else np.zeros_like(angle_rad, dtype=float)


def wrap(angle: np.ndarray | float) -> np.ndarray | float:
    """An angle in [-pi, pi): `angle` [rad], a number or an array."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _levels(settings: HeadingSettings, has_gyro: bool) -> tuple[dict[str, float], list[str]]:
    """The robot file's levels (guesses where auto) and the names of the auto ones."""
    names = list(GUESSES) if has_gyro else [n for n in GUESSES if not n.startswith("gyro")]
    levels, free = {}, []
    for name in names:
        value = getattr(settings, name)
        if value == "auto":
            levels[name] = GUESSES[name]
            free.append(name)
        else:
            levels[name] = float(value)
    return levels, free


def _wheel_density(levels: dict[str, float], turn: np.ndarray) -> np.ndarray:
    """S_w = (a + k |Omega|)^2 (module docstring)."""
    a, k = levels["wheel_yaw_rate_noise_rad_per_sqrt_s"], levels["wheel_yaw_rate_error_ratio"]
    out = np.empty(turn.size)
    wheel_density(np.ascontiguousarray(turn, dtype=float), float(a), float(k), out)
    return out


def _run(dt, rate, turn, gyro, has_gyro, index, vo_yaw, levels, bias_walk, p0_yaw, smooth):
    n = rate.shape[0]
    yaw, scale, var = np.empty(n), np.empty(n), np.empty(n)
    bias = np.empty(n if has_gyro else 1)  # without a gyro b is inert (+0) and not written
    cov = np.empty((n if smooth else 1, 6 if has_gyro else 2))  # heading_filter's layouts
    nll = heading_filter(
        dt,
        rate,
        gyro,
        has_gyro,
        _wheel_density(levels, turn),
        index,
        vo_yaw,
        levels["vo_yaw_noise_rad"] ** 2,
        p0_yaw,
        levels.get("gyro_noise_rad_per_sqrt_s", 1.0) ** 2,
        bias_walk**2,
        BIAS_PRIOR_STD**2,
        levels["wheel_yaw_scale_walk_per_sqrt_s"] ** 2,
        SCALE_PRIOR_STD**2,
        smooth,
        yaw,
        bias,
        scale,
        var,
        cov,
    )
    return yaw, bias, scale, var, nll


def vo_yaw_noise_guess(
    dt_s: float, rate: np.ndarray, index: np.ndarray, vo_yaw: np.ndarray
) -> float:
    """VO's yaw noise from the log: the robust scatter (1.4826 MAD) of VO's yaw increments
    against the wheels' over intervals that turned less than STRAIGHT_RAD (all intervals when
    fewer than 3 did), over sqrt(2); within 1e-5 and 0.5 rad.
    dt_s: the time base's step; rate: the wheels' yaw rate on it [rad/s]; index: the pose
    samples [index]; vo_yaw: the poses' yaw [rad].
    """
    # the wheels' yaw at the poses: only the rates before the last pose's sample are summed
    # (a running sum's prefix is the prefix's running sum: the same numbers; the whole hour's
    # cumsum and its two copies were 0.02 s and 87 MB for the first FIT_POSES poses)
    last = int(index[-1]) if index.size else 0
    psi = np.concatenate(([0.0], np.cumsum(rate[:last]) * dt_s))[index]
    wheel = np.diff(psi)
    d = wrap(np.diff(vo_yaw) - wheel)
    straight = np.abs(wheel) < STRAIGHT_RAD
    if np.count_nonzero(straight) >= 3:
        d = d[straight]
    mad = float(np.median(np.abs(d - np.median(d)))) if d.size else 0.0
    return float(np.clip(1.4826 * mad / np.sqrt(2.0), 1e-5, 0.5))


def fit_levels(
    dt_s: float,
    rate: np.ndarray,
    turn: np.ndarray,
    gyro: np.ndarray,
    has_gyro: bool,
    index: np.ndarray,
    vo_yaw: np.ndarray,
    settings: HeadingSettings,
) -> dict[str, float]:
    """The noise levels: the robot file's numbers (`settings`), the auto ones fitted (module
    docstring) on the first poses. dt_s: the time base's step; rate: the wheels' yaw rate
    [rad/s]; turn: the rate that scales their noise [rad/s]; gyro: the gyro's rate [rad/s],
    used when has_gyro; index: the pose samples [index]; vo_yaw: their yaw [rad].
    """
    levels, free = _levels(settings, has_gyro)
    if not free or index.size < MIN_FIT_POSES:
        return levels
    m = min(index.size, FIT_POSES)
    n = int(index[m - 1]) + 1
    start, pose_segment = segments(dt_s, n, index[:m])
    part = (rate[:n], np.ascontiguousarray(turn[:n]), gyro[:n] if has_gyro else gyro)
    walk = settings.gyro_bias_walk_rad_s_per_sqrt_s
    guesses = dict(GUESSES, vo_yaw_noise_rad=vo_yaw_noise_guess(dt_s, rate, index[:m], vo_yaw[:m]))
    levels.update((name, guesses[name]) for name in free)
    centre = np.log10([guesses[name] for name in free])
    spread = np.array(
        [VO_PRIOR_DECADES if n == "vo_yaw_noise_rad" else PRIOR_DECADES for n in free]
    )

    sums: dict[tuple[float, float, float], np.ndarray] = {}  # by (a, k, S_g): segment_sums

    def objective(x: np.ndarray) -> float:
        trial = {**levels, **dict(zip(free, 10.0**x, strict=True))}
        floor = trial["wheel_yaw_rate_noise_rad_per_sqrt_s"]
        ratio = trial["wheel_yaw_rate_error_ratio"]
        q_gyro = trial.get("gyro_noise_rad_per_sqrt_s", 1.0) ** 2
        key = (floor, ratio, q_gyro)
        found = sums.pop(key, None)  # a step in the VO noise or the scale walk reuses them
        if found is None:
            found = segment_sums(dt_s, start, *part, has_gyro, floor, ratio, q_gyro)
            if len(sums) >= 4:  # the latest few (the best's among them), 1-2 MB each
                sums.pop(next(iter(sums)))
        sums[key] = found
        nll = segment_filter(
            found,
            has_gyro,
            walk**2,
            trial["wheel_yaw_scale_walk_per_sqrt_s"] ** 2,
            10.0,
            BIAS_PRIOR_STD**2,
            SCALE_PRIOR_STD**2,
            pose_segment,
            np.ascontiguousarray(vo_yaw[:m]),
            trial["vo_yaw_noise_rad"] ** 2,
        )
        return nll + float(np.sum(((x - centre) / spread) ** 2))

    x = centre.copy()
    best = objective(x)
    for step in STEPS_DECADES:
        improved = True
        while improved:
            improved = False
            for i in range(x.size):
                for d in (step, -step):
                    trial = x.copy()
                    trial[i] += d
                    value = objective(trial)
                    if value < best - 1e-9:
                        x, best, improved = trial, value, True
                        break
    return {**levels, **dict(zip(free, (float(v) for v in 10.0**x), strict=True))}


def estimate_heading(
    dt_s: float,
    wheel_rate_rad_s: np.ndarray,
    settings: HeadingSettings,
    *,
    gyro_rad_s: np.ndarray | None = None,
    vo_index: np.ndarray | None = None,
    vo_yaw_rad: np.ndarray | None = None,
    turn_rate_rad_s: np.ndarray | None = None,
    smooth: bool = False,
) -> HeadingResult:
    """Yaw on the time base from the wheels' yaw rate (`wheel_rate_rad_s[k]`: over step
    k -> k+1), VO yaw at `vo_index` samples (sorted) and, when given, a gyro on the time base
    (finite everywhere). The wheels' noise S_w scales with |`turn_rate_rad_s`| (default: the
    wheels' rate; estimation.planar passes the observer's smooth one).

    Frame: with VO poses the first one sets the yaw (a diffuse prior, 10 rad^2); without, the
    start is yaw 0 (the start pose's frame).

    dt_s: the time base's step; wheel_rate_rad_s: `wheel_yaw_rate` on it; settings: the
    robot's `heading` section; gyro_rad_s: the gyro's yaw rate or None;
    vo_index: the pose samples [index] and vo_yaw_rad their yaw, or None; smooth: add the
    RTS backward pass.
    """
    rate = np.ascontiguousarray(wheel_rate_rad_s, dtype=float)
    turn = rate if turn_rate_rad_s is None else np.asarray(turn_rate_rad_s, dtype=float)
    has_vo = vo_index is not None and vo_index.size > 0
    index = np.asarray(vo_index if has_vo else np.zeros(0), dtype=np.int64)
    vo_yaw = np.asarray(vo_yaw_rad if has_vo else np.zeros(0), dtype=float)
    has_gyro = gyro_rad_s is not None
    gyro = np.ascontiguousarray(gyro_rad_s if has_gyro else np.zeros(1), dtype=float)
    levels = fit_levels(dt_s, rate, turn, gyro, has_gyro, index, vo_yaw, settings)
    walk = settings.gyro_bias_walk_rad_s_per_sqrt_s
    p0 = 10.0 if has_vo else 0.0
    inputs = (rate, turn, gyro, has_gyro, index, vo_yaw)
    yaw, bias, scale, var, _ = _run(dt_s, *inputs, levels, walk, p0, smooth)
    std = np.sqrt(np.maximum(var, 0.0, out=var), out=var)
    return HeadingResult(yaw, std, bias if has_gyro else None, levels, scale)
