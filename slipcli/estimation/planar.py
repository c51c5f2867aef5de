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

from dataclasses import dataclass

import numpy as np

from slipcli.data import Aligned, VoTrack
from slipcli.estimation.heading import estimate_heading, wheel_yaw_rate, wrap
from slipcli.robot import Robot

MIN_CHORD_M = 1e-4  # below this the wheels' path gives no direction: use the heading


@dataclass(frozen=True)
class Planar:
    """The pose track on the estimator's time base, and wheel odometry's in the same frame."""

    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    yaw_std_rad: np.ndarray
    gyro_bias_rad_s: np.ndarray | None
    x_wo_m: np.ndarray
    y_wo_m: np.ndarray
    yaw_wo_rad: np.ndarray


def gyro_on_grid(aligned: Aligned) -> np.ndarray | None:
    """The IMU's yaw rate interpolated on the time base, or None without one."""
    imu = aligned.imu
    if imu is None:
        return None
    ok = np.isfinite(imu.gyro_z_rad_s)
    if np.count_nonzero(ok) < 2:
        return None
    return np.interp(aligned.time_s, imu.time_s[ok], imu.gyro_z_rad_s[ok])


def vo_in_span(vo: VoTrack | None, time_s: np.ndarray, k0: int) -> VoTrack | None:
    """The VO poses inside the estimated span, or None with fewer than one."""
    if vo is None:
        return None
    keep = (vo.time_s >= time_s[k0]) & (vo.time_s <= time_s[-1])
    if not keep.any():
        return None
    return VoTrack(vo.time_s[keep], vo.x_m[keep], vo.y_m[keep], vo.yaw_rad[keep])


def vo_index(vo: VoTrack, time_s: np.ndarray) -> np.ndarray:
    """The first sample at or after each pose (the filters' update sample)."""
    return np.minimum(np.searchsorted(time_s, vo.time_s), time_s.size - 1).astype(np.int64)


def dead_reckon(
    along_m: np.ndarray, yaw_rad: np.ndarray, x0_m: float = 0.0, y0_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """x, y from the increments of a distance along the path and the heading (midpoint)."""
    ds = np.diff(along_m)
    mid = 0.5 * (yaw_rad[1:] + yaw_rad[:-1])
    x = np.concatenate(([x0_m], x0_m + np.cumsum(ds * np.cos(mid))))
    y = np.concatenate(([y0_m], y0_m + np.cumsum(ds * np.sin(mid))))
    return x, y


def vo_along_track(
    vo: VoTrack, time_s: np.ndarray, x_wo_m: np.ndarray, yaw_rad: np.ndarray
) -> np.ndarray:
    """VO positions along the path, 0 at the first pose (module docstring, `vo_along_track`).

    Per interval: the dead-reckoned displacement d (wheel odometry's increments along the
    heading) and its path length s; VO's displacement D counts as s (D . d) / |d|^2, the
    projection on d scaled from chord to arc. Where |d| < MIN_CHORD_M (standing, turning in
    place) D is projected on the heading at the interval's middle.
    """
    x, y = dead_reckon(x_wo_m, yaw_rad)
    px, py = np.interp(vo.time_s, time_s, x), np.interp(vo.time_s, time_s, y)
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
    dist = np.abs(np.diff(np.interp(t, time_s, path_m)))
    r = noise_m**2
    m = t.size
    d = np.zeros((m, 2))
    cov = np.zeros((m, 2, 2))
    pred_cov = np.zeros((m, 2, 2))
    d[0] = (rx[0], ry[0])
    cov[0] = np.eye(2) * r
    pred_cov[0] = cov[0]
    for j in range(1, m):
        pc = cov[j - 1] + np.eye(2) * ((drift_ratio * dist[j - 1]) ** 2 + 1e-12)
        pred_cov[j] = pc
        dj = d[j - 1].copy()
        across = np.array([[-np.sin(yaw_i[j]), np.cos(yaw_i[j])]])
        h_rows = np.eye(2) if smooth else across
        z = h_rows @ np.array([rx[j], ry[j]])
        s = h_rows @ pc @ h_rows.T + np.eye(h_rows.shape[0]) * r
        gain = pc @ h_rows.T @ np.linalg.inv(s)
        d[j] = dj + gain @ (z - h_rows @ dj)
        cov[j] = (np.eye(2) - gain @ h_rows) @ pc
    if smooth:
        for j in range(m - 2, -1, -1):
            c = cov[j] @ np.linalg.inv(pred_cov[j + 1])
            d[j] = d[j] + c @ (d[j + 1] - d[j])  # random walk: the prediction is d[j] itself
    return d[:, 0], d[:, 1]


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
    (the first pose's before it); smoothed, offsets interpolated in distance travelled."""
    h = robot.heading
    ox, oy = _offsets(vo, time_s, x, y, yaw, path_m, h.vo_position_noise_m, h.drift_ratio, smooth)
    if smooth:
        u = path_m + 1e-3 * time_s  # distance, strictly increasing (standing: by time)
        ui = np.interp(vo.time_s, time_s, u)
        return x + np.interp(u, ui, ox), y + np.interp(u, ui, oy)
    j = np.maximum(np.searchsorted(vo.time_s, time_s, side="right") - 1, 0)
    return x + ox[j], y + oy[j]


def anchor_to(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, k: float, pose: tuple[float, float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A track moved rigidly so that its pose at (fractional) sample k is `pose`."""
    idx = np.arange(x.size)
    x0, y0, a0 = (float(np.interp(k, idx, v)) for v in (x, y, yaw))
    rot = pose[2] - a0
    c, s = np.cos(rot), np.sin(rot)
    dx, dy = x - x0, y - y0
    return pose[0] + c * dx - s * dy, pose[1] + s * dx + c * dy, yaw + rot


def planar_layer(
    aligned: Aligned,
    robot: Robot,
    *,
    along_m: np.ndarray,
    x_wo_m: np.ndarray,
    v_l_mps: np.ndarray,
    v_r_mps: np.ndarray,
    start_index: int,
    fused_vo: bool,
    smooth: bool,
) -> Planar:
    """The planar track of a longitudinal estimate (module docstring).

    `fused_vo`: the method fuses VO (B, kalman, smoothed): heading and position corrected to
    the poses; A uses VO for nothing, so its pose is wheels (and gyro) only, in the start frame.
    """
    t, dt = aligned.time_s, aligned.dt_s
    p = robot.plant
    raw = wheel_yaw_rate(v_l_mps, v_r_mps, p.track_width_m, p.track_width_factor)
    rate = raw
    gyro = gyro_on_grid(aligned)
    vo = vo_in_span(aligned.vo, t, start_index) if fused_vo else None
    index = vo_index(vo, t) if vo is not None else None
    yaw_vo = vo.yaw_rad if vo is not None else None
    head = estimate_heading(
        dt, rate, robot.heading, gyro_rad_s=gyro, vo_index=index, vo_yaw_rad=yaw_vo, smooth=smooth
    )
    yaw = head.yaw_rad
    x, y = dead_reckon(along_m, yaw)
    if vo is not None:
        path = np.concatenate(([0.0], np.cumsum(np.abs(np.diff(along_m)))))
        x, y = correct_to_vo(vo, t, x, y, yaw, path, robot, smooth)
    yaw_wo = np.concatenate(([0.0], np.cumsum(raw[:-1] * dt)))
    x_wo, y_wo = dead_reckon(x_wo_m, yaw_wo)
    first = aligned.vo
    if first is not None and first.time_s.size and fused_vo:
        k = float(np.interp(first.time_s[0], t, np.arange(t.size)))
        pose = (float(first.x_m[0]), float(first.y_m[0]), float(np.nan_to_num(first.yaw_rad[0])))
        x_wo, y_wo, yaw_wo = anchor_to(x_wo, y_wo, yaw_wo, k, pose)
    return Planar(x, y, yaw, head.yaw_std_rad, head.gyro_bias_rad_s, x_wo, y_wo, yaw_wo)


def vo_reset_planar(
    vo: VoTrack, time_s: np.ndarray, x_wo_m: np.ndarray, yaw_rate_rad_s: np.ndarray, dt_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Baseline: wheel odometry (x_wo increments, uncorrected wheel yaw rate) reset to the full
    VO pose (x, y, yaw) at each pose; before the first pose, anchored to it."""
    yaw_wo = np.concatenate(([0.0], np.cumsum(yaw_rate_rad_s[:-1] * dt_s)))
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


__all__ = ["Planar", "planar_layer", "vo_reset_planar", "vo_along_track", "wrap"]
