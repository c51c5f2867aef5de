"""Results for other tools: an MCAP that opens in Foxglove beside the robot's own data, and a
TUM trajectory (`t x y z qx qy qz qw`) for evo and other evaluation tools.

Both exports write the planar pose (x, y, yaw about z; estimation.planar) in the frame
`slipcli`: the VO poses' frame for VO-fused methods, else the start pose's. An estimate
without a planar track is a distance on the x axis.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from slipcli.estimation.run import Estimate

POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "pose": {"type": "object"},
    },
}
STATE_FIELDS = ("x", "v", "slip_l", "slip_r", "fdr", "x_wo", "v_wo")
DEFAULT_MCAP_RATE_HZ = 50.0


def _stride(est: Estimate, rate_hz: float) -> int:
    dt = float(est.time_s[1] - est.time_s[0]) if est.time_s.size > 1 else 1.0
    return max(1, int(round(1.0 / (rate_hz * dt))))


def write_mcap(
    est: Estimate, path: Path, start_ns: int = 0, rate_hz: float = DEFAULT_MCAP_RATE_HZ
) -> int:
    """Pose (foxglove.PoseInFrame) and state time series (JSON) at the input's time stamps,
    every n-th sample for `rate_hz`; returns the number of samples written."""
    from mcap.writer import CompressionType, Writer

    rows = np.arange(0, est.time_s.size, _stride(est, rate_hz))
    ns = start_ns + np.round(est.time_s[rows] * 1e9).astype(np.int64)
    series = {
        "x": est.x_m,
        "v": est.v_mps,
        "slip_l": est.slip_l,
        "slip_r": est.slip_r,
        "fdr": est.fdr_n,
        "x_wo": est.x_wo_m,
        "v_wo": est.v_wo_mps,
    }
    values = {k: np.round(v[rows], 6).tolist() for k, v in series.items()}
    px, py, qz, qw = values["x"], [0.0] * rows.size, [0.0] * rows.size, [1.0] * rows.size
    if est.planar is not None:  # the planar pose (x, y, yaw about z)
        half = 0.5 * est.planar.yaw_rad[rows]
        px, py = np.round(est.planar.x_m[rows], 6).tolist(), np.round(est.planar.y_m[rows], 6)
        py, qz, qw = py.tolist(), np.sin(half).tolist(), np.cos(half).tolist()
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="slipcli")
        pose_schema = writer.register_schema(
            "foxglove.PoseInFrame", "jsonschema", json.dumps(POSE_SCHEMA).encode()
        )
        state_schema = writer.register_schema(
            "slipcli.State",
            "jsonschema",
            json.dumps(
                {"type": "object", "properties": {k: {"type": "number"} for k in STATE_FIELDS}}
            ).encode(),
        )
        pose_ch = writer.register_channel("/slipcli/pose", "json", pose_schema)
        state_ch = writer.register_channel("/slipcli/state", "json", state_schema)
        for i, t_ns in enumerate(ns.tolist()):
            stamp = {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}
            pose = {
                "timestamp": stamp,
                "frame_id": "slipcli",
                "pose": {
                    "position": {"x": px[i], "y": py[i], "z": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": qz[i], "w": qw[i]},
                },
            }
            writer.add_message(pose_ch, t_ns, json.dumps(pose).encode(), t_ns)
            state = {k: values[k][i] for k in STATE_FIELDS}
            writer.add_message(state_ch, t_ns, json.dumps(state).encode(), t_ns)
        writer.finish()
    return int(rows.size)


def write_tum(est: Estimate, path: Path, start_ns: int = 0) -> None:
    """Every sample as `t x y z qx qy qz qw` (space separated, no header): the planar pose
    (x, y, yaw about z) when the estimate has one, else the distance on the x axis."""
    n = est.time_s.size
    zeros, ones = np.zeros(n), np.ones(n)
    x, y, qz, qw = est.x_m, zeros, zeros, ones
    if est.planar is not None:
        half = 0.5 * est.planar.yaw_rad
        x, y, qz, qw = est.planar.x_m, est.planar.y_m, np.sin(half), np.cos(half)
    table = pa.table(
        {
            "t": np.round(est.time_s + start_ns * 1e-9, 6),
            "x": np.round(x, 6),
            "y": np.round(y, 6),
            "z": zeros,
            "qx": zeros,
            "qy": zeros,
            "qz": np.round(qz, 9),
            "qw": np.round(qw, 9),
        }
    )
    options = pacsv.WriteOptions(include_header=False, delimiter=" ", quoting_style="none")
    pacsv.write_csv(table, path, write_options=options)


TRUTH_TOPIC = "/ground_truth/odom"
TRUTH_STRIDE = 10  # truth odometry at a tenth of the log rate


def ros_stamp(ns: int) -> dict:
    """builtin_interfaces/Time from integer nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def odometry_msg(ns: int, x: float, y: float, yaw: float, v: float) -> dict:
    """nav_msgs/Odometry as a dict for mcap_ros2: pose (x, y, yaw) and forward speed v."""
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


def write_log_mcap(
    cols: dict[str, np.ndarray],
    path: Path,
    gear_ratio: float,
    joints: tuple[str, str] = ("left_wheel_joint", "right_wheel_joint"),
) -> None:
    """A simulated log as a ROS 2 MCAP, the way a robot would record it: JointState on
    /joint_states (wheel side: position = motor angle / G, effort = motor torque * G),
    Odometry VO on /vo/odom and truth Odometry (pose and twist) on /ground_truth/odom."""
    from mcap_ros2.writer import Writer

    from slipcli.sim.rosmsg import JOINT_STATE, ODOMETRY

    ns = np.round(cols["t"] * 1e9).astype(np.int64).tolist()
    vo_rows = set(np.flatnonzero(np.isfinite(cols["vo_x"])).tolist())
    with open(path, "wb") as f:
        writer = Writer(f)
        js = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE)
        od = writer.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY)
        for k, t_ns in enumerate(ns):
            msg = {
                "header": {"stamp": ros_stamp(t_ns), "frame_id": "base_link"},
                "name": list(joints),
                "position": [cols["enc_l"][k] / gear_ratio, cols["enc_r"][k] / gear_ratio],
                "velocity": [],
                "effort": [cols["torque_l"][k] * gear_ratio, cols["torque_r"][k] * gear_ratio],
            }
            writer.write_message("/joint_states", js, msg, log_time=t_ns, publish_time=t_ns)
            if k in vo_rows:
                vo = odometry_msg(t_ns, cols["vo_x"][k], cols["vo_y"][k], cols["vo_yaw"][k], 0.0)
                writer.write_message("/vo/odom", od, vo, log_time=t_ns, publish_time=t_ns)
            if k % TRUTH_STRIDE == 0:
                truth = odometry_msg(t_ns, cols["gt_x"][k], 0.0, 0.0, cols["gt_v"][k])
                writer.write_message(TRUTH_TOPIC, od, truth, log_time=t_ns, publish_time=t_ns)
        writer.finish()
