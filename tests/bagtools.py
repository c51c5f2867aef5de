"""Write test MCAP files and ROS 2 bags with the real writer libraries."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from slipcli.sim.ros2_log import odometry_msg, ros_stamp

G = 31.0
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)


def msgdef(name: str) -> str:
    return TYPESTORE.generate_msgdef(name, ros_version=2)[0]


def stamp(t: float) -> dict:
    return ros_stamp(int(round(t * 1e9)))


def joint_msg(
    t, cols, k, side="wheel", names=("left_wheel_joint", "right_wheel_joint"), frame="base_link"
):
    scale = 1 / G if side == "wheel" else 1.0
    return {
        "header": {"stamp": stamp(t), "frame_id": frame},
        "name": list(names),
        "position": [cols["enc_l"][k] * scale, cols["enc_r"][k] * scale],
        "velocity": [],
        "effort": [cols["torque_l"][k] / scale, cols["torque_r"][k] / scale],
    }


def odom_msg(t, x, y, yaw=0.0):
    return odometry_msg(int(round(t * 1e9)), x, y, yaw, 0.0)


def write_ros2_mcap(
    path: Path,
    cols: dict,
    *,
    side="wheel",
    compression=CompressionType.ZSTD,
    chunk_size=1 << 20,
    joint_msgs=None,
    torque_topic=False,
    log_jitter_ns=0,
    offset_ns=0,
    imu_msgs=None,
    imu_topic="/imu/data",
):
    """JointState on /joint_states at every sample, Odometry on /vo/odom at VO rows;
    `offset_ns` shifts every stamp (e.g. to epoch time); `imu_msgs(t, cols, k)`: an Imu
    message dict (or None) per sample on `imu_topic`."""
    with open(path, "wb") as f:
        writer = Ros2Writer(f, chunk_size=chunk_size, compression=compression)
        js = writer.register_msgdef(
            "sensor_msgs/msg/JointState", msgdef("sensor_msgs/msg/JointState")
        )
        od = writer.register_msgdef("nav_msgs/msg/Odometry", msgdef("nav_msgs/msg/Odometry"))
        fa = writer.register_msgdef(
            "std_msgs/msg/Float64MultiArray", msgdef("std_msgs/msg/Float64MultiArray")
        )
        imu = writer.register_msgdef("sensor_msgs/msg/Imu", msgdef("sensor_msgs/msg/Imu"))
        vo_rows = set(np.flatnonzero(np.isfinite(cols["vo_x"])).tolist())
        rng = np.random.default_rng(0)
        for k, t in enumerate(cols["t"].tolist()):
            stamp_ns = int(round(t * 1e9)) + offset_ns
            log_ns = stamp_ns + int(rng.integers(0, log_jitter_ns + 1))
            msg = joint_msgs(t, cols, k) if joint_msgs else joint_msg(t, cols, k, side)
            if offset_ns:
                msg["header"]["stamp"] = ros_stamp(stamp_ns)
            writer.write_message("/joint_states", js, msg, log_time=log_ns, publish_time=log_ns)
            reading = imu_msgs(t, cols, k) if imu_msgs else None
            if reading is not None:
                writer.write_message(imu_topic, imu, reading, log_time=log_ns, publish_time=log_ns)
            if torque_topic:
                data = {
                    "layout": {"dim": [], "data_offset": 0},
                    "data": [cols["torque_l"][k], cols["torque_r"][k]],
                }
                writer.write_message(
                    "/wheel_torque_cmd", fa, data, log_time=log_ns, publish_time=log_ns
                )
            if k in vo_rows:
                writer.write_message(
                    "/vo/odom",
                    od,
                    odometry_msg(
                        stamp_ns, cols["vo_x"][k], cols["vo_y"][k], cols["vo_yaw"][k], 0.0
                    ),
                    log_time=log_ns,
                    publish_time=log_ns,
                )
        writer.finish()
    return path


def write_json_mcap(path: Path, cols: dict, compression=CompressionType.LZ4):
    """foxglove.JointStates and foxglove.PoseInFrame as JSON (motor side joints)."""
    with open(path, "wb") as f:
        writer = McapWriter(f, compression=compression)
        writer.start()
        sj = writer.register_schema("foxglove.JointStates", "jsonschema", b"{}")
        sp = writer.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
        cj = writer.register_channel("/joint_states", "json", sj)
        cp = writer.register_channel("/vo/odom", "json", sp)
        for k, t in enumerate(cols["t"].tolist()):
            ns = int(round(t * 1e9))
            ts = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
            obj = {
                "timestamp": ts,
                "joints": [
                    {
                        "name": "left_wheel_joint",
                        "position": cols["enc_l"][k] / G,
                        "effort": cols["torque_l"][k] * G,
                    },
                    {
                        "name": "right_wheel_joint",
                        "position": cols["enc_r"][k] / G,
                        "effort": cols["torque_r"][k] * G,
                    },
                ],
            }
            writer.add_message(cj, ns, json.dumps(obj).encode(), ns)
            if np.isfinite(cols["vo_x"][k]):
                pose = {
                    "timestamp": ts,
                    "frame_id": "odom",
                    "pose": {
                        "position": {"x": cols["vo_x"][k], "y": cols["vo_y"][k], "z": 0},
                        "orientation": {
                            "x": 0,
                            "y": 0,
                            "z": float(np.sin(0.5 * cols["vo_yaw"][k])),
                            "w": float(np.cos(0.5 * cols["vo_yaw"][k])),
                        },
                    },
                }
                writer.add_message(cp, ns, json.dumps(pose).encode(), ns)
        writer.finish()
    return path


def write_rosbag2(folder: Path, cols: dict):
    """A ROS 2 bag folder (metadata.yaml + .mcap) written by rosbags."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    JointState = TYPESTORE.types["sensor_msgs/msg/JointState"]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    with Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/joint_states", JointState.__msgtype__, typestore=TYPESTORE)
        for k, t in enumerate(cols["t"].tolist()):
            st = stamp(t)
            msg = JointState(
                header=Header(stamp=Time(sec=st["sec"], nanosec=st["nanosec"]), frame_id="base"),
                name=["left_wheel_joint", "right_wheel_joint"],
                position=np.array([cols["enc_l"][k] / G, cols["enc_r"][k] / G]),
                velocity=np.array([], dtype=np.float64),
                effort=np.array([cols["torque_l"][k] * G, cols["torque_r"][k] * G]),
            )
            writer.write(
                conn, int(round(t * 1e9)), TYPESTORE.serialize_cdr(msg, JointState.__msgtype__)
            )
    return folder
