"""Planar motion (x, y, yaw) as a layer over the longitudinal estimate; numpy only, no files.

The longitudinal methods estimate the distance travelled along the path, x_hat (eqs. (2),
(16)-(19)); this layer turns it into a pose:
1. heading from the wheels' yaw rate, VO yaw and a gyro (estimation.heading): causal for A,
   B and kalman, smoothed (RTS) for smoothed. The wheels' rate is not corrected by the
   method's slip: one body speed leaves the slip that differs between the wheels
   unobservable, and scaling by the common slip V_hat / V_w made the heading worse on the
   planar bench (median 0.36 deg against 0.11 deg for B, F_dr_hat right or 20 % off):
   V_hat's errors are larger than the slip they would correct;
2. x, y = the increments of x_hat along the heading (midpoint yaw per step);
3. with VO, the first pose anchors the frame (x, y, yaw in the VO poses' frame; without VO
   the start pose's: x forward, y left, yaw counter-clockwise); then the 2-D residuals to the
   VO poses are fused in a random-walk offset filter (drift_ratio per metre travelled, VO
   noise vo_position_noise_m). Causal methods fuse only the residual across the heading: the
   longitudinal method already fuses the along-track part (B's eqs. (17)-(19)), so a straight
   run keeps exactly today's x. The smoother fuses the whole 2-D residual with an RTS pass and
   spreads it along the path (linear in distance travelled between poses).

VO for the longitudinal methods (`vo_along_track`): each VO increment is projected on the
direction the wheels' path took over that interval (the chord of the dead-reckoned path) and
scaled from chord to arc length, so that a turn between poses neither shortens the path nor
reads as a lateral error. Projecting every pose on the first pose's direction
(`VoTrack.along_track_m`) is wrong as soon as the robot turns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slipcli.data import Aligned, VoTrack
from slipcli.estimation.compiled import compiled
from slipcli.estimation.heading import (
    HeadingResult,
    estimate_heading,
    step_rate,
    wheel_yaw_rate,
    wrap,
)
from slipcli.estimation.planar_kernel import (
    interp_sorted,
    reckon,
    reckon_at,
    wheel_step_rate,
    y_std_causal,
)
from slipcli.robot import Robot

MIN_CHORD_M = 1e-4  # below this the wheels' path gives no direction: use the heading


@dataclass(frozen=True)
class Planar:
    """The pose track on the estimator's time base (wheel odometry's: `wheel_odometry_planar`)."""

    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    yaw_std_rad: np.ndarray
    gyro_bias_rad_s: np.ndarray | None
    y_std_m: np.ndarray | None = None  # 1-sigma of y, kalman and smoothed only (position_std)


def gyro_on_grid(aligned: Aligned) -> np.ndarray | None:
    """The IMU's yaw rate interpolated on `aligned`'s time base [rad/s], or None without one."""
    imu = aligned.imu
    if imu is None:
        return None
    ok = np.isfinite(imu.gyro_z_rad_s)
    if np.count_nonzero(ok) < 2:
        return None
    return np.interp(aligned.time_s, imu.time_s[ok], imu.gyro_z_rad_s[ok])


def vo_in_span(vo: VoTrack | None, time_s: np.ndarray, k0: int) -> VoTrack | None:
    """The VO poses `vo` inside the estimated span time_s[k0:] (k0 the start sample), or None
    with fewer than one.
    """
    if vo is None:
        return None
    keep = (vo.time_s >= time_s[k0]) & (vo.time_s <= time_s[-1])
    if not keep.any():
        return None
    return VoTrack(vo.time_s[keep], vo.x_m[keep], vo.y_m[keep], vo.yaw_rad[keep])


def vo_index(vo: VoTrack, time_s: np.ndarray) -> np.ndarray:
    """The first sample of `time_s` at or after each pose of `vo` (the filters' update sample)."""
    return np.minimum(np.searchsorted(time_s, vo.time_s), time_s.size - 1).astype(np.int64)


def dead_reckon(
    along_m: np.ndarray, yaw_rad: np.ndarray, x0_m: float = 0.0, y0_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """x, y [m] from the increments of a distance along the path and the heading (midpoint).

    along_m: the distance along the path; yaw_rad: the heading, on the same samples;
    x0_m, y0_m: the start position.
    """
    along = np.ascontiguousarray(along_m, dtype=float)
    x, y, path = np.empty(along.size), np.empty(along.size), np.empty(along.size)
    reckon(along, np.ascontiguousarray(yaw_rad, dtype=float), float(x0_m), float(y0_m), x, y, path)
    return x, y


def _reckoned_at(
    times_s: np.ndarray, time_s: np.ndarray, along_m: np.ndarray, yaw_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """np.interp(times_s, time_s, x) and the same of y for (x, y) = dead_reckon(along_m,
    yaw_rad), reckoned only at the samples that bracket `times_s` (and both ends): over
    those knots np.interp meets the same two on each side of a time, so the numbers are the
    same without the full-length track."""
    n = time_s.size
    j = np.clip(np.searchsorted(time_s, times_s, side="right") - 1, 0, n - 1)
    take = np.unique(np.concatenate(([0, n - 1], j, np.minimum(j + 1, n - 1)))).astype(np.int64)
    xs, ys = np.empty(take.size), np.empty(take.size)
    reckon_at(np.ascontiguousarray(along_m, dtype=float),
              np.ascontiguousarray(yaw_rad, dtype=float), take, xs, ys)  # fmt: skip
    knots = time_s[take]
    return np.interp(times_s, knots, xs), np.interp(times_s, knots, ys)


def vo_along_track(
    vo: VoTrack, time_s: np.ndarray, x_wo_m: np.ndarray, yaw_rad: np.ndarray
) -> np.ndarray:
    """VO positions along the path, 0 at the first pose (module docstring, `vo_along_track`).

    Per interval: the dead-reckoned displacement d (wheel odometry's increments along the
    heading) and its path length s; VO's displacement D counts as s (D . d) / |d|^2, the
    projection on d scaled from chord to arc. Where |d| < MIN_CHORD_M (standing, turning in
    place) D is projected on the heading at the interval's middle.

    vo: the poses; time_s: the time base; x_wo_m: wheel odometry and yaw_rad the heading on
    it. Returns one along-track position per pose [m].
    """
    px, py = _reckoned_at(vo.time_s, time_s, x_wo_m, yaw_rad)
    s = np.interp(vo.time_s, time_s, x_wo_m)
    dx, dy, ds = np.diff(px), np.diff(py), np.diff(s)
    vx, vy = np.diff(vo.x_m), np.diff(vo.y_m)
    chord2 = dx * dx + dy * dy
    moving = chord2 >= MIN_CHORD_M**2
    mid = np.interp(0.5 * (vo.time_s[1:] + vo.time_s[:-1]), time_s, yaw_rad)
    step = vx * np.cos(mid) + vy * np.sin(mid)
    safe = np.where(moving, chord2, 1.0)
    step = np.where(moving, ds * (vx * dx + vy * dy) / safe, step)
    return np.concatenate(([0.0], np.cumsum(step)))


def _offsets(
    vo: VoTrack,
    time_s: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    path_m: np.ndarray,
    noise_m: float,
    drift_ratio: float,
    smooth: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Offset (dx, dy) per VO pose: the first pose anchors the frame in full; then a random
    walk (drift_ratio x distance per interval) measured by the residual to each pose, across
    the heading only (causal) or in full with an RTS pass (smooth)."""
    t = vo.time_s
    rx = vo.x_m - np.interp(t, time_s, x)
    ry = vo.y_m - np.interp(t, time_s, y)
    yaw_i = np.interp(t, time_s, yaw)
    q = (drift_ratio * np.abs(np.diff(np.interp(t, time_s, path_m)))) ** 2 + 1e-12
    return _offset_filter(rx, ry, yaw_i, q, noise_m**2, smooth)[:2]


@compiled
def _offset_filter(rx, ry, yaw, q, r, smooth):
    """2-D random-walk offset d, P = [[a, b], [b, c]]; H = I (smooth) or the across-heading
    row (-sin, cos); RTS with C = P_f P_p^-1 (F = I). Returns dx, dy and P's a, b, c per pose
    (filtered, or smoothed)."""
    m = rx.shape[0]
    dx, dy = np.empty(m), np.empty(m)
    fa, fb, fc = np.empty(m), np.empty(m), np.empty(m)
    dx[0], dy[0] = rx[0], ry[0]
    a, b, c = r, 0.0, r
    fa[0], fb[0], fc[0] = a, b, c
    for j in range(1, m):
        a += q[j - 1]
        c += q[j - 1]
        ex, ey = rx[j] - dx[j - 1], ry[j] - dy[j - 1]
        if smooth:  # S = P + R I, K = P S^-1
            sa, sb, sc = a + r, b, c + r
            det = sa * sc - sb * sb
            ia, ib, ic = sc / det, -sb / det, sa / det
            ka, kb = a * ia + b * ib, a * ib + b * ic
            kc, kd = b * ia + c * ib, b * ib + c * ic
            dx[j] = dx[j - 1] + ka * ex + kb * ey
            dy[j] = dy[j - 1] + kc * ex + kd * ey
            a, b, c = a - (ka * a + kb * b), b - (ka * b + kb * c), c - (kc * b + kd * c)
        else:
            hx, hy = -math.sin(yaw[j]), math.cos(yaw[j])
            ph_x, ph_y = a * hx + b * hy, b * hx + c * hy
            s = hx * ph_x + hy * ph_y + r
            gx, gy = ph_x / s, ph_y / s
            inn = hx * ex + hy * ey
            dx[j] = dx[j - 1] + gx * inn
            dy[j] = dy[j - 1] + gy * inn
            a, b, c = a - gx * ph_x, b - gx * ph_y, c - gy * ph_y
        fa[j], fb[j], fc[j] = a, b, c
    if smooth:
        for j in range(m - 2, -1, -1):
            pa, pb, pc = fa[j] + q[j], fb[j], fc[j] + q[j]
            det = pa * pc - pb * pb
            ia, ib, ic = pc / det, -pb / det, pa / det
            ca, cb = fa[j] * ia + fb[j] * ib, fa[j] * ib + fb[j] * ic
            cc, cd = fb[j] * ia + fc[j] * ib, fb[j] * ib + fc[j] * ic
            ex, ey = dx[j + 1] - dx[j], dy[j + 1] - dy[j]
            dx[j] += ca * ex + cb * ey
            dy[j] += cc * ex + cd * ey
            # P_s = P_f + C (P_s,j+1 - P_p) C'
            ea, eb, ec = fa[j + 1] - pa, fb[j + 1] - pb, fc[j + 1] - pc
            ga, gb = ca * ea + cb * eb, ca * eb + cb * ec
            gc, gd = cc * ea + cd * eb, cc * eb + cd * ec
            fa[j] += ga * ca + gb * cb
            fb[j] += ga * cc + gb * cd
            fc[j] += gc * cc + gd * cd
    return dx, dy, fa, fb, fc


def correct_to_vo(
    vo: VoTrack,
    time_s: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    path_m: np.ndarray,
    robot: Robot,
    smooth: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """x, y corrected to the VO poses: causal, the latest pose's offset from that pose on
    (the first pose's before it); smoothed, offsets interpolated in distance travelled.

    vo: the poses; time_s: the time base; x, y: the dead-reckoned track on it [m]; yaw: its
    heading [rad]; path_m: the distance travelled; robot: its `heading` section sets the
    offsets' noise; smooth: smoothed (offline) rather than causal.
    """
    if smooth:
        xy = np.stack((x, y))
        return _smoothed_to_vo(vo, time_s, xy, yaw, path_m, robot, with_std=False)[:2]
    h = robot.heading
    ox, oy = _offsets(vo, time_s, x, y, yaw, path_m, h.vo_position_noise_m, h.drift_ratio, smooth)
    xo, yo = np.empty(time_s.size), np.empty(time_s.size)
    _hold_offsets(time_s, vo.time_s, ox, oy, x, y, xo, yo)
    return xo, yo


def _smoothed_to_vo(
    vo: VoTrack,
    time_s: np.ndarray,
    xy: np.ndarray,
    yaw: np.ndarray,
    path_m: np.ndarray,
    robot: Robot,
    with_std: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """correct_to_vo and (`with_std`) y_std of the smoothed layer in one pass: the offsets and
    their across variance interpolated in distance travelled together (one walk over the
    time base instead of three), from one offset filter run (the two ran the same one).
    `xy`: rows x, y (the dead-reckoned track), corrected in place, and with `with_std` a third
    row that receives y_std; the rest as correct_to_vo's. Returns x, y, y_std (xy's rows)."""
    h = robot.heading
    t = vo.time_s
    x, y = xy[0], xy[1]
    rx, ry = vo.x_m - np.interp(t, time_s, x), vo.y_m - np.interp(t, time_s, y)
    yaw_i = np.interp(t, time_s, yaw)
    q = (h.drift_ratio * np.abs(np.diff(np.interp(t, time_s, path_m)))) ** 2 + 1e-12
    ox, oy, _, _, pc = _offset_filter(rx, ry, yaw_i, q, h.vo_position_noise_m**2, True)
    u = np.multiply(time_s, 1e-3)  # distance, strictly increasing (standing: by time):
    u = np.add(u, path_m, out=u)  # path_m + 1e-3 time_s, without a second temporary
    rows = np.stack((ox, oy, pc) if with_std else (ox, oy))
    interp_sorted(u, np.interp(t, time_s, u), rows, xy, 2)  # x, y += np.interp(u, ui, row)
    return x, y, (np.sqrt(xy[2], out=xy[2]) if with_std else None)


@compiled
def _hold_offsets(time_s, vo_time, ox, oy, x, y, xo, yo):
    """Into xo, yo: x, y plus the latest pose's offset (the first pose's before it)."""
    n, m = time_s.shape[0], vo_time.shape[0]
    j = 0
    for k in range(n):
        while j + 1 < m and vo_time[j + 1] <= time_s[k]:
            j += 1
        xo[k], yo[k] = x[k] + ox[j], y[k] + oy[j]


def y_std(
    vo: VoTrack,
    time_s: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    yaw: np.ndarray,
    path_m: np.ndarray,
    robot: Robot,
    smooth: bool,
    along_std_m: np.ndarray,
) -> np.ndarray:
    """1-sigma of y [m] under the planar layer's model: the offset filter's covariance P at the
    poses, grown by the drift (drift_ratio x distance)^2 since the latest pose (causal) or
    interpolated in distance between the smoothed poses' (smooth; the bridge between poses
    is taken as linear). Causal, P is used across the heading only and the along-track part
    is the longitudinal filter's `along_std_m`; smoothed, P is the whole 2-D covariance.
    vo: the poses; time_s: the time base; x, y: the track [m]; yaw: its heading [rad];
    path_m: the distance travelled; robot: its `heading` section (noise, drift_ratio).
    """
    if smooth:
        xy = np.stack((x, y, np.empty(x.size)))
        return _smoothed_to_vo(vo, time_s, xy, yaw, path_m, robot, with_std=True)[2]
    h = robot.heading
    t = vo.time_s
    rx, ry = vo.x_m - np.interp(t, time_s, x), vo.y_m - np.interp(t, time_s, y)
    yaw_i = np.interp(t, time_s, yaw)
    s_i = np.interp(t, time_s, path_m)
    q = (h.drift_ratio * np.abs(np.diff(s_i))) ** 2 + 1e-12
    _, _, pa, pb, pc = _offset_filter(rx, ry, yaw_i, q, h.vo_position_noise_m**2, smooth)
    sn, cs = np.sin(yaw_i), np.cos(yaw_i)  # per pose; then per sample, with the drift since:
    across = sn * sn * pa - 2.0 * sn * cs * pb + cs * cs * pc
    out = np.empty(time_s.size)
    y_std_causal(time_s, t, s_i, across, path_m, yaw, along_std_m, h.drift_ratio, out)
    return out


def anchor_to(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, k: float, pose: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A track moved rigidly so that its pose at (fractional) sample k is `pose`.

    x, y: the track [m]; yaw: its heading [rad]; k: the sample [index, fractional];
    pose: (x [m], y [m], yaw [rad]).
    """
    idx = np.arange(x.size)
    x0, y0, a0 = (float(np.interp(k, idx, v)) for v in (x, y, yaw))
    rot = pose[2] - a0
    c, s = np.cos(rot), np.sin(rot)
    dx, dy = x - x0, y - y0
    return pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, yaw + rot


def heading_of(
    aligned: Aligned,
    robot: Robot,
    v_l_mps: np.ndarray,
    v_r_mps: np.ndarray,
    *,
    fused_vo: bool,
    smooth: bool,
) -> HeadingResult:
    """The heading on the time base from the wheels (the encoder angles' increments, noise
    scaled by the observer's speeds `v_l_mps`, `v_r_mps`), the gyro and (`fused_vo`) the VO
    poses' yaw: causal, or smoothed (`smooth`, estimation.heading).

    aligned: the log (encoders, gyro and VO); robot: track width and the `heading` section.
    """
    p = robot.plant
    smooth_rate = wheel_yaw_rate(v_l_mps, v_r_mps, p.track_width_m, p.track_width_factor)
    vo = vo_in_span(aligned.vo, aligned.time_s, 0) if fused_vo else None
    return estimate_heading(
        aligned.dt_s,
        _wheel_rate(aligned, robot),
        robot.heading,
        gyro_rad_s=gyro_on_grid(aligned),
        vo_index=None if vo is None else vo_index(vo, aligned.time_s),
        vo_yaw_rad=None if vo is None else vo.yaw_rad,
        turn_rate_rad_s=smooth_rate,
        smooth=smooth,
    )


def _wheel_rate(aligned: Aligned, robot: Robot) -> np.ndarray:
    """step_rate(wheel_yaw(aligned, robot), dt) in one pass (the same numbers)."""
    if aligned.n < 2:
        return step_rate(wheel_yaw(aligned, robot), aligned.dt_s)
    p = robot.plant
    out = np.empty(aligned.n)
    wheel_step_rate(np.ascontiguousarray(aligned.angle_l_rad, dtype=float),
                    np.ascontiguousarray(aligned.angle_r_rad, dtype=float),
                    p.r_over_g_m / (p.track_width_factor * p.track_width_m),
                    float(aligned.dt_s), out)  # fmt: skip
    return out


def planar_layer(
    aligned: Aligned,
    robot: Robot,
    heading: HeadingResult,
    along_m: np.ndarray,
    start_index: int,
    *,
    fused_vo: bool,
    smooth: bool,
    along_std_m: np.ndarray | None = None,
) -> Planar:
    """The planar track of a longitudinal estimate `along_m` with `heading` (module docstring).
    `along_std_m` (the Kalman methods' 1-sigma of `along_m`): also y's 1-sigma (y_std).

    `fused_vo`: the method fuses VO (B, kalman, smoothed): heading and position corrected to
    the poses; A uses VO for nothing, so its pose is wheels (and gyro) only, in the start frame.
    `smooth`: the offline method (smoothed): the 2-D residuals are smoothed, not filtered.
    aligned: the log; robot: its `heading` section; start_index: the estimator's first sample.
    """
    t = aligned.time_s
    yaw = heading.yaw_rad
    along = np.ascontiguousarray(along_m, dtype=float)
    vo = vo_in_span(aligned.vo, t, start_index) if fused_vo else None
    smoothed_std = vo is not None and smooth and along_std_m is not None
    xy = np.empty((3 if smoothed_std else 2, along.size))  # x, y [, y_std]: filled in place
    x, y, path = xy[0], xy[1], np.empty(along.size)
    reckon(along, np.ascontiguousarray(yaw, dtype=float), 0.0, 0.0, x, y, path)
    std = None
    if vo is not None and smooth:
        x, y, std = _smoothed_to_vo(vo, t, xy, yaw, path, robot, smoothed_std)
    elif vo is not None:
        if along_std_m is not None:
            std = y_std(vo, t, x, y, yaw, path, robot, smooth, along_std_m)
        x, y = correct_to_vo(vo, t, x, y, yaw, path, robot, smooth)
    return Planar(x, y, yaw, heading.yaw_std_rad, heading.gyro_bias_rad_s, std)


def wheel_yaw(aligned: Aligned, robot: Robot) -> np.ndarray:
    """Wheel odometry's yaw [rad]: (r/G)(d theta_r - d theta_l) / (chi W) since the first
    sample of `aligned`, with r/G, chi and W from `robot`.
    """
    p = robot.plant
    d = (aligned.angle_r_rad - aligned.angle_r_rad[0]) - (
        aligned.angle_l_rad - aligned.angle_l_rad[0]
    )
    return d * (p.r_over_g_m / (p.track_width_factor * p.track_width_m))


def wheel_odometry_planar(
    aligned: Aligned, robot: Robot, x_wo_m: np.ndarray, anchor: VoTrack | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Baseline: wheel odometry in 2-D (x_wo increments along the wheels' yaw), in the start
    frame, or moved rigidly onto the first pose of `anchor` (VO frame).

    aligned: the log; robot: r/G and the track width; x_wo_m: wheel odometry on aligned's
    time base. Returns x [m], y [m], yaw [rad].
    """
    yaw = wheel_yaw(aligned, robot)
    x, y = dead_reckon(x_wo_m, yaw)
    if anchor is None or anchor.time_s.size == 0:
        return x, y, yaw
    k = float(np.interp(anchor.time_s[0], aligned.time_s, np.arange(aligned.n)))
    pose = (float(anchor.x_m[0]), float(anchor.y_m[0]), float(np.nan_to_num(anchor.yaw_rad[0])))
    return anchor_to(x, y, yaw, k, pose)


def vo_reset_planar(
    vo: VoTrack, time_s: np.ndarray, x_wo_m: np.ndarray, yaw_wo_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Baseline: wheel odometry (x_wo increments along the wheels' yaw) reset to the full VO
    pose (x, y, yaw) at each pose; before the first pose, anchored to it.

    vo: the poses; time_s: the time base; x_wo_m: wheel odometry on it; yaw_wo_rad: the
    wheels' yaw (`wheel_yaw`). Returns x [m], y [m], yaw [rad].
    """
    yaw_wo = yaw_wo_rad
    x_dr, y_dr = dead_reckon(x_wo_m, yaw_wo)
    idx = np.arange(time_s.size)
    kf = np.interp(vo.time_s, time_s, idx)
    j = np.searchsorted(vo.time_s, time_s, side="right") - 1
    j = np.maximum(j, 0)
    x0, y0, a0 = (np.interp(kf, idx, v) for v in (x_dr, y_dr, yaw_wo))
    rot = np.nan_to_num(vo.yaw_rad) - a0
    c, s = np.cos(rot[j]), np.sin(rot[j])
    dx, dy = x_dr - x0[j], y_dr - y0[j]
    x = vo.x_m[j] + c * dx - s * dy
    y = vo.y_m[j] + s * dx + c * dy
    return x, y, yaw_wo + rot[j]


__all__ = [
    "Planar",
    "planar_layer",
    "vo_along_track",
    "vo_reset_planar",
    "wheel_odometry_planar",
    "wrap",
]
