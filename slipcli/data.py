"""The data types passed along the pipeline: a read Log, and the Aligned arrays the estimator eats.

Plain named numpy arrays in SI units, motor side; no IO here. Readers build a `Log`,
`logs.align` turns it into `Aligned`, the estimator and metrics consume `Aligned`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class VoTrack:
    """Visual odometry poses at their own (sparse) times."""

    time_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    std_m: np.ndarray | None = None  # per-pose position 1-sigma from the message covariance

    def along_track_m(self) -> np.ndarray:
        """Positions projected on the direction of travel in the frame of the first pose."""
        dx = self.x_m - self.x_m[0]
        dy = self.y_m - self.y_m[0]
        yaw0 = self.yaw_rad[0] if np.isfinite(self.yaw_rad[0]) else 0.0
        return dx * np.cos(yaw0) + dy * np.sin(yaw0)


@dataclass(frozen=True)
class Truth:
    """Ground truth at its own times; any of the signals may be absent (None)."""

    time_s: np.ndarray
    x_m: np.ndarray | None = None
    v_mps: np.ndarray | None = None
    slip_l: np.ndarray | None = None
    slip_r: np.ndarray | None = None
    fdr_n: np.ndarray | None = None
    y_m: np.ndarray | None = None  # planar truth: x_m, y_m, yaw_rad in the world frame
    yaw_rad: np.ndarray | None = None

    def along_path_m(self) -> np.ndarray | None:
        """Signed distance travelled along the path [m], 0 at the first sample: for a planar
        truth the increments on its own heading (midpoint yaw; NaN rows held over), else x_m."""
        if self.x_m is None or self.y_m is None or self.yaw_rad is None:
            return self.x_m
        ok = np.isfinite(self.x_m) & np.isfinite(self.y_m) & np.isfinite(self.yaw_rad)
        x, y, yaw = self.x_m[ok], self.y_m[ok], np.unwrap(self.yaw_rad[ok])
        mid = 0.5 * (yaw[1:] + yaw[:-1])
        steps = np.diff(x) * np.cos(mid) + np.diff(y) * np.sin(mid)
        along = np.concatenate(([0.0], np.cumsum(steps)))
        return np.interp(self.time_s, self.time_s[ok], along)


@dataclass(frozen=True)
class Imu:
    """IMU readings at their own times: forward acceleration and yaw rate (NaN where absent).

    `accel_x_mps2` is the raw specific force along the robot's forward axis; subtract
    `accel_bias_mps2` (its median while the wheels stood: sensor bias plus g sin(pitch) of
    where it stood) for dV/dt on level ground. A changing slope is not removed (no attitude).
    """

    time_s: np.ndarray
    accel_x_mps2: np.ndarray
    gyro_z_rad_s: np.ndarray
    accel_bias_mps2: float = 0.0


@dataclass(frozen=True)
class Log:
    """A log as read: own (possibly irregular) time stamps, motor-side SI units.

    Times are seconds since the first sample; `start_ns` says when that was. Epoch stamps
    (1.7e9 s) in float64 resolve only 0.24 us, enough to move a held torque by a sample.
    """

    source: str
    time_s: np.ndarray
    torque_l_nm: np.ndarray
    torque_r_nm: np.ndarray
    angle_l_rad: np.ndarray
    angle_r_rad: np.ndarray
    vo: VoTrack | None = None
    truth: Truth | None = None
    warnings: tuple[str, ...] = field(default=())
    start_ns: int = 0  # absolute time of time_s == 0 (times are kept relative: precision)
    imu: Imu | None = None
    # per input column: rows_hz, update_hz (held values: the real update rate), held
    signals: dict[str, dict[str, float | bool]] = field(default_factory=dict)
    sha256: str | None = None  # of the file, where the reader took it while reading (CSV)


@dataclass(frozen=True)
class Aligned:
    """A log on the estimator's uniform time base; VO and truth stay sparse."""

    source: str
    time_s: np.ndarray
    dt_s: float
    torque_l_nm: np.ndarray
    torque_r_nm: np.ndarray
    angle_l_rad: np.ndarray
    angle_r_rad: np.ndarray
    vo: VoTrack | None = None
    truth: Truth | None = None
    warnings: tuple[str, ...] = field(default=())
    start_ns: int = 0  # absolute time of time_s == 0
    imu: Imu | None = None
    filter_tau_s: float = 1.0e-2  # the observer's tau, as chosen for this log (see align)
    # how the rates were chosen: sample_time_s, filter_tau_s, max_gap_s, and per signal rates
    rates: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.time_s.size)
