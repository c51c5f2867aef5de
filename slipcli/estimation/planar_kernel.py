"""The planar layer's per-sample loops (estimation.planar): dead reckoning, the causal y_std
and interpolation on a sorted time base. numba, no files.

Each loop computes what the numpy expressions it replaces computed, element by element in
the same order (bit-identical; tests/test_speed_kernels.py holds those expressions as the
reference), in one pass and without their temporaries: on the one-hour log the numpy forms
spent 0.7 s in y_std alone (each 3.6 M-sample temporary is 29 MB of fresh pages). Outputs
come from the caller (np.empty): numpy's large allocations are backed by huge pages, numba's
are not (about 7000 page faults per hour-long array against 500).
"""

from __future__ import annotations

import math

import numpy as np

from slipcli.estimation.compiled import compiled


@compiled
def reckon(along, yaw, x0, y0, x, y, path):
    """x, y (filled) from the increments of `along` along the midpoint heading, and `path`
    the distance travelled (the running sum of |increment|). cos and sin are taken again
    only when the midpoint heading changes (a causal heading without a gyro holds still
    between poses)."""
    n = along.shape[0]
    x[0], y[0], path[0] = x0, y0, 0.0
    last, c, s = math.nan, 1.0, 0.0
    for k in range(1, n):
        ds = along[k] - along[k - 1]
        path[k] = path[k - 1] + abs(ds)
        if ds == 0.0:
            x[k], y[k] = x[k - 1], y[k - 1]
            continue
        mid = 0.5 * (yaw[k] + yaw[k - 1])
        if mid != last:  # NaN: always taken again
            c, s, last = math.cos(mid), math.sin(mid), mid
        x[k] = x[k - 1] + ds * c
        y[k] = y[k - 1] + ds * s


@compiled
def reckon_at(along, yaw, take, xs, ys):
    """reckon's x, y from (0, 0) at the sorted samples `take` only, into xs, ys (the loop
    the same, without the full-length outputs)."""
    n = along.shape[0]
    x = y = 0.0
    last, c, s = math.nan, 1.0, 0.0
    i = 0
    while i < take.shape[0] and take[i] == 0:
        xs[i], ys[i] = x, y
        i += 1
    for k in range(1, n):
        ds = along[k] - along[k - 1]
        if ds != 0.0:
            mid = 0.5 * (yaw[k] + yaw[k - 1])
            if mid != last:
                c, s, last = math.cos(mid), math.sin(mid), mid
            x = x + ds * c
            y = y + ds * s
        while i < take.shape[0] and take[i] == k:
            xs[i], ys[i] = x, y
            i += 1


@compiled
def y_std_causal(time_s, pose_time, pose_path, pose_across, path, yaw, along_std, drift, out):
    """Into `out`, per sample: sqrt(sin^2(yaw) along_std^2 + cos^2(yaw) (across_j + (drift
    |path - path_j|)^2)), j the latest pose at or before it (the first before any);
    `pose_across` is the offset filter's variance across the pose's heading
    (estimation.planar.y_std)."""
    n, m = time_s.shape[0], pose_time.shape[0]
    j = 0
    last, sy, cy = math.nan, 0.0, 1.0
    for k in range(n):
        while j + 1 < m and pose_time[j + 1] <= time_s[k]:
            j += 1
        g = drift * abs(path[k] - pose_path[j])
        across = pose_across[j] + g * g
        if yaw[k] != last:
            sy, cy, last = math.sin(yaw[k]), math.cos(yaw[k]), yaw[k]
        a = along_std[k]
        out[k] = math.sqrt(sy * sy * (a * a) + cy * cy * across)


@compiled
def interp_sorted(x, xp, fp, out, onto):
    """out[i] = np.interp(x, xp, fp[i]) for each row i of `fp`, for a non-decreasing `x` (one walk
    instead of a binary search per sample and row); numpy's rules kept: fp's ends outside
    xp, the value at an exact knot, the slopes taken once per knot interval (as numpy does
    for fewer knots than samples), the NaN fallbacks. The first `onto` rows are added onto
    what `out` holds instead (out[i] += np.interp(...): the same sum, a + b = b + a, without
    a temporary per row)."""
    n, m, rows = x.shape[0], xp.shape[0], fp.shape[0]
    slopes = np.empty((rows, max(m - 1, 0)))
    for i in range(rows):
        for j in range(m - 1):
            width = xp[j + 1] - xp[j]  # 0 at a repeated knot, whose interval holds no x
            slopes[i, j] = (fp[i, j + 1] - fp[i, j]) / width if width != 0.0 else 0.0
    j = 0
    for k in range(n):
        v = x[k]
        if math.isnan(v):
            for i in range(rows):
                _put(out, i, k, v, onto)
            continue
        if v < xp[0]:
            for i in range(rows):
                _put(out, i, k, fp[i, 0], onto)
            continue
        if v >= xp[m - 1]:  # above: the right end; at it: its value
            for i in range(rows):
                _put(out, i, k, fp[i, m - 1], onto)
            continue
        while xp[j + 1] <= v:
            j += 1
        while xp[j] > v:  # x not sorted after a NaN: walk back
            j -= 1
        for i in range(rows):
            if xp[j] == v:
                _put(out, i, k, fp[i, j], onto)
                continue
            slope = slopes[i, j]
            r = slope * (v - xp[j]) + fp[i, j]
            if math.isnan(r):
                r = slope * (v - xp[j + 1]) + fp[i, j + 1]
                if math.isnan(r) and fp[i, j] == fp[i, j + 1]:
                    r = fp[i, j]
            _put(out, i, k, r, onto)


@compiled
def _put(out, i, k, value, onto):
    """out[i, k] = value, or out[i, k] += value for the first `onto` rows."""
    if i < onto:
        out[i, k] += value
    else:
        out[i, k] = value


@compiled
def wheel_step_rate(angle_l, angle_r, scale, dt, out):
    """Into `out`: the step rate (estimation.heading.step_rate) of wheel odometry's yaw
    ((angle_r - angle_r[0]) - (angle_l - angle_l[0])) scale (estimation.planar.wheel_yaw), the
    last step's repeated; at least two samples."""
    n = angle_l.shape[0]
    l0, r0 = angle_l[0], angle_r[0]
    prev = ((angle_r[0] - r0) - (angle_l[0] - l0)) * scale
    for k in range(n - 1):
        yaw = ((angle_r[k + 1] - r0) - (angle_l[k + 1] - l0)) * scale
        out[k] = (yaw - prev) / dt
        prev = yaw
    out[n - 1] = out[n - 2]
