"""Is an estimate physically plausible, judged by what the log itself shows?

`check_health(estimate, aligned, robot)` compares the estimate with the wheels (and VO or
truth where the log has them) and with what friction can give, and returns flags, the
figures behind them and one warning line per finding. Pure: numpy only, no files.

Checks (thresholds generous on purpose: a flag means the result is not to be trusted):

- speed: max |V_hat| above 3x the fastest wheel (V_omega of either side; at least 0.1 m/s).
- force: |sum F_x_hat| of eq. (2) above mu M g with mu = 1.5 on more than 1 % of the samples.
- fdr: F_dr_hat outside [0, M g] at any sample.
- slip_bound: a slip ratio pinned at its bound (|lambda| >= 0.99) on more than 20 % of the
  time the wheels turn.
- stuck: V_hat at rest (|V_hat| < 0.02 m/s) on more than 20 % of the time the wheels turn
  faster than a quarter of their top speed (and VO, if any, moves).
- distance: the estimate's distance over the wheels' distance outside [0.5, 2] (wheels
  over 1 m).
- truth: position RMSE above 3x wheel odometry's, where the log has a position truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slipcli.data import Aligned
from slipcli.estimation.run import Estimate
from slipcli.evaluation.metrics import truth_on_grid
from slipcli.robot import Robot

STANDARD_GRAVITY = 9.80665
SPEED_FACTOR = 3.0
MIN_WHEEL_SPEED_MPS = 0.1
MU_MAX = 1.5
FORCE_SHARE = 0.01
SLIP_BOUND = 0.99
SHARE = 0.2
REST_MPS = 0.02
DISTANCE_RATIO = 2.0
MIN_DISTANCE_M = 1.0
TRUTH_FACTOR = 3.0


@dataclass(frozen=True)
class Health:
    """Flags (True: a finding), the figures they rest on, and one warning per finding."""

    flags: dict[str, bool]
    figures: dict[str, float | None]
    warnings: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not any(self.flags.values())

    def summary(self) -> str:
        """One line for a plot or a table: 'ok' or the names of the findings."""
        bad = [k for k, v in self.flags.items() if v]
        return "ok" if not bad else "implausible: " + ", ".join(bad)

    def to_dict(self) -> dict[str, Any]:
        """The check as report.json's `health` block: ok, flags, figures."""
        return {"ok": self.ok, "flags": dict(self.flags), "figures": dict(self.figures)}


def _wheel_speeds(aligned: Aligned, robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    c = robot.plant.r_over_g_m
    t = aligned.time_s
    return np.gradient(aligned.angle_l_rad, t) * c, np.gradient(aligned.angle_r_rad, t) * c


def _share(condition: np.ndarray, within: np.ndarray) -> float:
    count = int(np.count_nonzero(within))
    return float(np.count_nonzero(condition & within)) / count if count else 0.0


def check_health(
    estimate: Estimate,
    aligned: Aligned,
    robot: Robot,
    truth: dict[str, np.ndarray] | None = None,
) -> Health:
    """Check `estimate` against the wheels, friction, F_dr's range, VO and truth of the log
    `aligned`, with `robot`'s plant (mass, r/G, Coulomb friction). truth:
    `truth_on_grid(estimate, aligned)` if the caller has it (None: computed here).
    """
    source = aligned.source
    mass_kg = robot.plant.mass_kg
    weight_n = mass_kg * STANDARD_GRAVITY
    v_l, v_r = _wheel_speeds(aligned, robot)
    wheel_fast = np.maximum(np.abs(v_l), np.abs(v_r))
    v_abs = np.abs(estimate.v_mps)
    flags: dict[str, bool] = {}
    figures: dict[str, float | None] = {}
    out: list[str] = []

    top_wheel = float(np.max(wheel_fast))
    top_est = float(np.max(v_abs))
    figures.update(max_speed_mps=top_est, max_wheel_speed_mps=top_wheel)
    flags["speed"] = top_est > SPEED_FACTOR * max(top_wheel, MIN_WHEEL_SPEED_MPS)
    if flags["speed"]:
        out.append(
            f"{source}: estimated speed reaches {top_est:.3g} m/s, over {SPEED_FACTOR:g}x the"
            f" fastest wheel ({top_wheel:.3g} m/s): the estimate has diverged"
        )

    limit_n = MU_MAX * weight_n
    over = np.abs(estimate.force_sum_n) > limit_n
    share_over = float(np.mean(over))
    figures.update(
        max_force_n=float(np.max(np.abs(estimate.force_sum_n))),
        force_limit_n=limit_n,
        force_over_share=share_over,
    )
    flags["force"] = share_over > FORCE_SHARE
    if flags["force"]:
        out.append(
            f"{source}: |sum F_x_hat| exceeds mu M g = {limit_n:.3g} N (mu = {MU_MAX:g}) on"
            f" {share_over:.1%} of the samples (max {figures['max_force_n']:.3g} N): more than"
            f" friction can give; check torque_constant_nm_per_a, gear_ratio and the torque units"
        )

    fdr_lo, fdr_hi = float(np.min(estimate.fdr_n)), float(np.max(estimate.fdr_n))
    figures.update(min_fdr_n=fdr_lo, max_fdr_n=fdr_hi, weight_n=weight_n)
    flags["fdr"] = fdr_lo < 0 or fdr_hi > weight_n
    if flags["fdr"]:
        out.append(
            f"{source}: F_dr_hat spans {fdr_lo:.3g}..{fdr_hi:.3g} N, outside [0, M g ="
            f" {weight_n:.3g} N]"
        )

    turning = wheel_fast > REST_MPS
    pinned = (np.abs(estimate.slip_l) >= SLIP_BOUND) | (np.abs(estimate.slip_r) >= SLIP_BOUND)
    share_pinned = _share(pinned, turning)
    figures["slip_at_bound_share"] = share_pinned
    flags["slip_bound"] = share_pinned > SHARE
    if flags["slip_bound"]:
        out.append(
            f"{source}: a slip ratio sits at its bound (|lambda| >= {SLIP_BOUND:g}) for"
            f" {share_pinned:.0%} of the time the wheels turn"
        )

    fast = wheel_fast > max(0.25 * top_wheel, REST_MPS)
    if aligned.vo is not None and aligned.vo.time_s.size >= 2:
        vo_t = aligned.vo.time_s
        vo_speed = np.abs(np.diff(estimate.vo_along_m(aligned.vo))) / np.diff(vo_t)
        at = np.clip(np.searchsorted(vo_t, aligned.time_s) - 1, 0, vo_speed.size - 1)
        fast &= vo_speed[at] > REST_MPS
    share_stuck = _share(v_abs < REST_MPS, fast)
    figures["stuck_share"] = share_stuck
    flags["stuck"] = share_stuck > SHARE
    if flags["stuck"]:
        out.append(
            f"{source}: estimated speed stays at rest for {share_stuck:.0%} of the time the"
            f" wheels turn faster than {max(0.25 * top_wheel, REST_MPS):.2g} m/s"
        )

    d_est = float(np.sum(np.abs(np.diff(estimate.x_m))))
    d_wo = float(np.sum(np.abs(np.diff(estimate.x_wo_m))))
    ratio = d_est / d_wo if d_wo > 0 else None
    figures.update(distance_m=d_est, wheel_distance_m=d_wo, distance_ratio=ratio)
    flags["distance"] = (
        d_wo > MIN_DISTANCE_M
        and ratio is not None
        and not 1 / DISTANCE_RATIO <= ratio <= DISTANCE_RATIO
    )
    if flags["distance"]:
        out.append(
            f"{source}: the estimate travels {d_est:.4g} m where the wheels did {d_wo:.4g} m"
            f" ({ratio:.3g}x)"
        )

    truth = truth_on_grid(estimate, aligned) if truth is None else truth
    flags["truth"] = False
    figures.update(rmse_m=None, wheel_odometry_rmse_m=None)
    if "x_m" in truth:
        rmse = float(np.sqrt(np.mean((estimate.x_m - truth["x_m"]) ** 2)))
        rmse_wo = float(np.sqrt(np.mean((estimate.x_wo_m - truth["x_m"]) ** 2)))
        figures.update(rmse_m=rmse, wheel_odometry_rmse_m=rmse_wo)
        flags["truth"] = rmse > TRUTH_FACTOR * rmse_wo
        if flags["truth"]:
            out.append(
                f"{source}: Estimation {estimate.method.value} position RMSE {rmse:.3g} m is"
                f" {rmse / rmse_wo:.3g}x wheel odometry's ({rmse_wo:.3g} m): do not use it"
                f" over wheel odometry"
            )
    return Health(flags, figures, tuple(out))
