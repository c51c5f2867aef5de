"""A simulated log written as a ROS 2 MCAP, the way a robot would record it (`slipcli
simulate out.mcap`): what the CSV of the same run holds, on the topics the robot file's
`mcap` section reads by default, so both read back to the same estimate.

- /joint_states, sensor_msgs/JointState at every sample, wheel side (ROS defines it at the
  joint): position = motor angle / G, effort = motor torque * G;
- /vo/odom, nav_msgs/Odometry at the VO poses (x, y, yaw);
- /ground_truth/odom, nav_msgs/Odometry every TRUTH_DECIMATION samples: the planar pose
  (x, y, yaw; y = yaw = 0 on the straight scenarios) and the forward speed;
- /imu/data, sensor_msgs/Imu at every sample when the run has an IMU column (`imu_wz`, the
  planar scenarios' gyro; `imu_ax` if present): a field the run lacks is flagged absent
  with covariance[0] = -1, as the message definition asks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slipcli.sim.rosmsg import IMU, JOINT_STATE, ODOMETRY

JOINT_TOPIC = "/joint_states"
VO_TOPIC = "/vo/odom"
TRUTH_TOPIC = "/ground_truth/odom"
IMU_TOPIC = "/imu/data"
TRUTH_DECIMATION = 10  # truth odometry at a tenth of the log rate
NO_DATA = [-1.0] + [0.0] * 8  # covariance of a field the sensor does not give


def ros_stamp(ns: int) -> dict:
    """builtin_interfaces/Time from integer nanoseconds `ns`."""
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def odometry_msg(ns: int, x: float, y: float, yaw: float, v: float) -> dict:
    """nav_msgs/Odometry as a dict for mcap_ros2: pose (x [m], y [m], yaw [rad]) and
    forward speed v [m/s], stamped `ns` [ns]."""
    return {
        "header": {"stamp": ros_stamp(ns), "frame_id": "odom"},
        "child_frame_id": "base_link",
        "pose": {
            "pose": {
                "position": {"x": x, "y": y, "z": 0.0},
                "orientation": {
                    "x": 0.0,
                    "y": 0.0,
                    "z": float(np.sin(yaw / 2)),
                    "w": float(np.cos(yaw / 2)),
                },
            },
            "covariance": [0.0] * 36,
        },
        "twist": {
            "twist": {
                "linear": {"x": v, "y": 0.0, "z": 0.0},
                "angular": {"x": 0.0, "y": 0.0, "z": 0.0},
            },
            "covariance": [0.0] * 36,
        },
    }


def imu_msg(ns: int, accel_x_mps2: float | None, gyro_z_rad_s: float | None) -> dict:
    """sensor_msgs/Imu as a dict for mcap_ros2 at `ns` (integer nanoseconds): forward specific
    force accel_x_mps2 and yaw rate gyro_z_rad_s; None marks a field the sensor does not give
    (covariance[0] = -1). No orientation estimate (its covariance[0] = -1 too).
    """
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
    return {
        "header": {"stamp": ros_stamp(ns), "frame_id": "imu_link"},
        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        "orientation_covariance": NO_DATA,
        "angular_velocity": {**zero, "z": 0.0 if gyro_z_rad_s is None else gyro_z_rad_s},
        "angular_velocity_covariance": NO_DATA if gyro_z_rad_s is None else [0.0] * 9,
        "linear_acceleration": {**zero, "x": 0.0 if accel_x_mps2 is None else accel_x_mps2},
        "linear_acceleration_covariance": NO_DATA if accel_x_mps2 is None else [0.0] * 9,
    }


def write_log_mcap(
    cols: dict[str, np.ndarray],
    path: Path,
    gear_ratio: float,
    joints: tuple[str, str] = ("left_wheel_joint", "right_wheel_joint"),
) -> None:
    """The simulated log `cols` (the table's columns: t [s], motor-side torque_* [N m] and
    enc_* [rad], vo_*, gt_*, imu_*) as a ROS 2 MCAP at `path` (module docstring); `gear_ratio`
    G turns motor side into the joints' wheel side."""
    from mcap_ros2.writer import Writer

    ns = np.round(cols["t"] * 1e9).astype(np.int64).tolist()
    vo_rows = set(np.flatnonzero(np.isfinite(cols["vo_x"])).tolist())
    zeros = np.zeros(len(ns))
    truth_y, truth_yaw = cols.get("gt_y", zeros), cols.get("gt_yaw", zeros)
    accel, gyro = cols.get("imu_ax"), cols.get("imu_wz")
    with open(path, "wb") as f:
        writer = Writer(f)
        js = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        od = writer.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY)
        imu = writer.register_msgdef("sensor_msgs/msg/Imu", IMU)
        for k, t_ns in enumerate(ns):
            msg = {
                "header": {"stamp": ros_stamp(t_ns), "frame_id": "base_link"},
                "name": list(joints),
                "position": [cols["enc_l"][k] / gear_ratio, cols["enc_r"][k] / gear_ratio],
                "velocity": [],
                "effort": [cols["torque_l"][k] * gear_ratio, cols["torque_r"][k] * gear_ratio],
            }
            writer.write_message(JOINT_TOPIC, js, msg, log_time=t_ns, publish_time=t_ns)
            if accel is not None or gyro is not None:
                ax = None if accel is None or not np.isfinite(accel[k]) else float(accel[k])
                wz = None if gyro is None or not np.isfinite(gyro[k]) else float(gyro[k])
                reading = imu_msg(t_ns, ax, wz)
                writer.write_message(IMU_TOPIC, imu, reading, log_time=t_ns, publish_time=t_ns)
            if k in vo_rows:
                vo = odometry_msg(t_ns, cols["vo_x"][k], cols["vo_y"][k], cols["vo_yaw"][k], 0.0)
                writer.write_message(VO_TOPIC, od, vo, log_time=t_ns, publish_time=t_ns)
            if k % TRUTH_DECIMATION == 0:
                pose = (cols["gt_x"][k], truth_y[k], truth_yaw[k], cols["gt_v"][k])
                truth = odometry_msg(t_ns, *(float(v) for v in pose))
                writer.write_message(TRUTH_TOPIC, od, truth, log_time=t_ns, publish_time=t_ns)
        writer.finish()
