"""Instantaneous speed observer (paper Sec. IV): correct V_hat and F_dr_hat when a VO pose arrives.

With dx = x_hat[m,K] - x_VO[m+1] (estimate minus measurement), T1 the actual time since the
previous pose, dV = V_hat - V at the start of that interval and dF = F_dr_hat - F_dr, the
position error is dx = dV T1 - s dF T1^2 / (2M) (s = +1 driving forward, -1 reversing; the
paper's robot only drives forward). Eqs. (18)-(24), with two corrections from NOTES.md
(checked by tests on simulated data):

- eq. (19) carries gamma_2, not gamma_1;
- eq. (23) has the wrong sign on its last term: the velocity error at the end of the
  interval is dV - s (T1/M) dF, so V_hat[m+1,0] = V_hat[m,K] - dV_hat + s (T1/M) dF_hat.

Two additions (issue 12), both in the fast path here and in the literal reference:

- The F_dr gain is bounded for short intervals: eq. (21) divides by T1^2, so VO noise
  sigma scatters F_dr_hat by about 2 M gamma_2 sqrt(2) sigma / T1^2 (3.6 N at 20 mm and
  T1 = 0.5 s) while the force error's own signature in dx shrinks as T1^2. Below
  FDR_GAIN_INTERVAL_S (the paper's T1 = 1 s, for which (25) was designed) the divisor
  stays at FDR_GAIN_INTERVAL_S^2: the F_dr step is what a 1 s interval would justify, and
  gamma_2 is in effect scaled by (T1 / FDR_GAIN_INTERVAL_S)^2. The paper's 1 s case is
  unchanged; the error map stays inside the unit circle (|eigenvalues| < 1, tested).
- After an interval that began at rest (`iso_update_from_rest`), V = 0 at the start of the
  motion is known, so dV = 0 and the whole of dx is the resistance error acting over the
  time spent moving, T_mov: dx = -s dF T_mov^2 / (2M), eq. (19) with gamma_2 = 1 and T_mov
  for T1 (gain bounded as above); V_hat takes the matching end-of-motion correction of (23).
- A bound from the held steps (`held_force`): with F_dr_hat above the truth, the cruise
  force cannot keep V_hat up; it falls to 0 and is held there while the wheels still drive
  (sre.py). Those steps contribute nothing to dx's dependence on F_dr (eq. (19) assumes
  free integration), so (21) undershoots: on a concrete run with F_dr_hat 1.2x the truth it
  took 19.2 -> 18.2 -> 17.1 -> 16.2 N, one newton per pose, while x_hat lagged by up to
  0.15 m. But the held steps are evidence in their own right: the wheels turn, so the body
  moves with them (the traction bound already keeps V <= V_w), and eq. (2) at V = V_w gives
  F_dr = sum F_x_hat - M dV_w/dt (- b |V_w| for a speed-dependent F_dr). After an update,
  F_dr_hat[m+1] = min((22), that mean over the interval's held steps). Only steps after
  V_hat has been above 0 since the start of motion count: during a start from rest the
  observer's F_x_hat lags the torque (dfo.py) and understates the force, which pulled
  F_dr_hat low on aluminium runs (bench/bench_accuracy.py); only intervals that get a
  correction count (an interval that ends in a stop holds V_hat = 0 while the motor brakes
  the wheels to a stop), only steps with |V_w| above eq. (4)'s epsilon (wheels creeping at
  1.5 mm/s into a stop carry 11 N, below the moving F_dr: on skid_turns they pulled the
  last F_dr_hat from 15.6 to 11.6 N), and only runs of at least MIN_UPDATE_STEPS held steps
  in a row (where holding toggles with the force's noise, the held steps are the low-force
  ones: single steps pulled F_dr_hat from 14.8 to 6.4 N against a true 16-20 N on a
  jittered bench run). The bound only lowers F_dr_hat: held steps never occur with F_dr_hat
  below the force.

VO noise weights (issue 12, cause 3; the paper takes VO as exact). With VO noise R per pose
(`MotionProblem.vo_std_m`), eq. (24)'s hard reset puts each pose's noise into x_hat, and
eq. (21) turns the difference of two poses' noise into an F_dr step of 2 M gamma_2 / T1^2
times it (20 mm and T1 = 0.5 s: 3.6 N). `vo_shares` weighs both by innovation covariance
matching, C = the mean square of an innovation over the last NOISE_WINDOW poses:

- x_hat[m+1,0] = x_hat[m,K] - K_x dx with K_x = max(0, 1 - R[m+1] / C_dx): dx's mean square
  is P + R, P being x_hat's error variance before the pose, so K_x estimates the scalar
  Kalman gain P / (P + R);
- eqs. (20)-(23) take K_d d in place of dx, where d = dx - r[m] is the interval's own
  mismatch (x_hat's displacement over the interval less VO's; r[m] = (1 - K_x) dx[m] is
  what the last pose left in x_hat) and K_d = max(0, 1 - (R[m] + R[m+1]) / C_d). Eqs.
  (18)-(19) assume x_hat[m,0] = x_VO[m]; fed dx after a partial reset, the observer's
  error map of (x, V, F_dr) is not stable for K_x <= 0.5 (an eigenvalue on or outside the
  unit circle).
  Scaling gamma_1 and gamma_2 by one K_d in (0, 1] keeps (25)'s eigenvalues inside it
  (their product is 1 - K_d; tests/test_iso_noise.py).

After an interval in which V_hat left 0, each mean square C also holds a prior worth one
pose, C = (R + P_0 + n C_window) / (n + 1) (for d with both poses' R), P_0 being the square
of the error eq. (17) would build over the interval (over the time moving, after rest) if
F_dr_hat were off by its whole value (`model_prior`): where the window's poses at rest
say the model is good but it cannot be yet (the first updates after rest, with mismatches
of 10-17 mm on the paper's scenario while the window gave K_d 0.55-0.66), VO is trusted
nearly fully; P_0 grows with T^4, so long intervals on slipping ground lean on VO too.

With exact VO (R = 0) both shares are 1 and this is the paper's observer; the bounded F_dr
gain above stays (without it, the from-rest update's short intervals at 20 mm VO took a
run from 11 to 62 mm).

Sign convention of matrix (25): the paper's state is (V_hat - V, F_dr - F_dr_hat) (its
first factor [[1, T1/M], [0, 1]] propagates a velocity error by +T1/M per unit of it),
i.e. the resistance error enters as truth minus estimate. The tests measure the map of
`iso_update` in that convention (tests/iso_map.py) and compare it with (25) entry by entry.
"""

from __future__ import annotations

from slipcli.estimation.compiled import compiled

# Intervals shorter than this (s) correct F_dr by no more than an interval of this length would.
FDR_GAIN_INTERVAL_S = 1.0
# VO poses over which the innovations' mean squares are taken (vo_shares).
NOISE_WINDOW = 10


@compiled
def model_prior(fdr_n: float, interval_s: float, mass_kg: float) -> float:
    """P_0 [m^2]: the square of the position error eq. (17) builds over an interval of
    interval_s moving if F_dr_hat were off by its whole value, (F_dr_hat T^2 / 2M)^2 (the
    double integral of eq. (16)'s force error); the prior innovation variance before the
    window knows the model (module docstring)."""
    return (fdr_n * interval_s * interval_s / (2.0 * mass_kg)) ** 2


@compiled
def with_prior(mean_m2: float, seen: int, prior_m2: float) -> float:
    """The mean square of `seen` innovations with a prior worth one of them [m^2]."""
    return (prior_m2 + seen * mean_m2) / (1.0 + seen)


@compiled
def vo_shares(
    dx2_m2: float, mis2_m2: float, var_m2: float, var_last_m2: float
) -> tuple[float, float]:
    """(K_x, K_d): the share of dx = x_hat - x_VO that resets x_hat (eq. (24) weighted) and
    the share of the interval's mismatch d that eqs. (20)-(23) take (module docstring).

    dx2_m2, mis2_m2: mean squares of dx and of d over the last NOISE_WINDOW poses [m^2];
    var_m2, var_last_m2: the VO noise variance of this pose and of the last one [m^2].
    """
    k_x = 1.0 if dx2_m2 <= 0.0 else max(0.0, 1.0 - var_m2 / dx2_m2)  # P / (P + R)
    noise = var_m2 + var_last_m2  # d holds both poses' noise
    k_d = 1.0 if mis2_m2 <= 0.0 else max(0.0, 1.0 - noise / mis2_m2)
    return k_x, k_d


@compiled
def iso_update(
    dx_m: float,
    v_mps: float,
    fdr_n: float,
    interval_s: float,
    mass_kg: float,
    gamma_1: float,
    gamma_2: float,
    direction: int,
    gain_interval_s: float,
) -> tuple[float, float]:
    """One observer update from the position error dx_m = x_hat - x_VO over `interval_s`:
    (V_hat[m+1, 0], F_dr_hat[m+1]). Compiled: the integrator's kernel calls it (sre.py)."""
    dv = gamma_1 * dx_m / interval_s  # eq. (20)
    span = max(interval_s, gain_interval_s)  # the bounded F_dr gain (module docstring)
    dfdr = -direction * 2.0 * mass_kg * gamma_2 * dx_m / span**2  # eq. (21)
    fdr_new = fdr_n - dfdr  # eq. (22)
    v_new = v_mps - dv + direction * interval_s / mass_kg * dfdr  # eq. (23), sign corrected
    if fdr_new < 0.0:
        # A resistance cannot push the robot; the stiction model needs F_dr >= 0.
        fdr_new = 0.0
    return v_new, fdr_new


@compiled
def iso_update_from_rest(
    dx_m: float,
    v_mps: float,
    fdr_n: float,
    moving_s: float,
    mass_kg: float,
    direction: int,
    gain_interval_s: float,
) -> tuple[float, float]:
    """The update after an interval that began at rest, `moving_s` spent moving since V = 0:
    dV = 0 is known, so all of dx is the resistance error (eq. (19) with gamma_2 = 1)."""
    span = max(moving_s, gain_interval_s)
    dfdr = -direction * 2.0 * mass_kg * dx_m / span**2  # eq. (21), gamma_2 = 1
    fdr_new = fdr_n - dfdr  # eq. (22)
    v_new = v_mps + direction * moving_s / mass_kg * dfdr  # eq. (23) with dV = 0
    if fdr_new < 0.0:
        fdr_new = 0.0
    return v_new, fdr_new


@compiled
def held_force(held_drive_ns: float, held_steps: int, dt_s: float) -> float:
    """The resistance the held steps show, eq. (2) at V = V_w (module docstring) [N]: the
    bound on F_dr_hat[m+1]. `held_drive_ns` sums over the `held_steps` steps of `dt_s` the
    impulse s (integral of sum F_x_hat - M dV_w) - T_2 b |V_w| [N s]."""
    return held_drive_ns / (held_steps * dt_s)
