"""Benchmark of issue 4: reading a ROS 2 JointState topic from MCAP, slipcli's fast path vs
mcap_ros2's iter_decoded_messages on the same file (values compared), and `slipcli estimate`
end to end on a one-hour 1 kHz bag. Issue 16: reading a bag where JointState, Imu and four
other topics interleave at 1 kHz each (the record walk must stay linear in records).

Issue 17: the same 10-minute JointState + VO messages as a ROS 2 sqlite3 bag and a ROS 1
bag (read through rosbags), against the MCAP.

Run: python bench/bench_bag.py [--minutes 10] [--mixed-minutes 10] [--repeat 3] [--skip-e2e]
     [--skip-rosbags]
Files are written once into a temporary folder by the real mcap writer, with CDR payloads
built from one mcap_ros2-serialised template message.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.writer import Writer

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from bagtools import joint_msg, msgdef, odom_msg  # noqa: E402
from hour_log import hour_columns, time_estimate  # noqa: E402

from slipcli.logs.mcap_cdr import joint_layout  # noqa: E402
from slipcli.logs.mcap_decode import decode_joint_states  # noqa: E402
from slipcli.logs.mcap_records import scan  # noqa: E402

JOINTS = ["left_wheel_joint", "right_wheel_joint"]


def write_bag(path: Path, cols: dict) -> int:
    """JointState at every sample and Odometry at VO rows, zstd chunks of 1 MiB."""
    from mcap_ros2._dynamic import serialize_dynamic

    js_def = msgdef("sensor_msgs/msg/JointState")
    od_def = msgdef("nav_msgs/msg/Odometry")
    encode_js = serialize_dynamic("sensor_msgs/msg/JointState", js_def)[
        "sensor_msgs/msg/JointState"
    ]
    encode_od = serialize_dynamic("nav_msgs/msg/Odometry", od_def)["nav_msgs/msg/Odometry"]
    template = np.frombuffer(encode_js(joint_msg(0.0, cols, 0)), dtype=np.uint8)
    layout = joint_layout(template.tobytes())
    n = cols["t"].size
    payload = np.tile(template, (n, 1))
    ns = np.round(cols["t"] * 1e9).astype(np.int64)
    payload[:, 4:8] = (ns // 10**9).astype("<i4").view(np.uint8).reshape(n, 4)
    payload[:, 8:12] = (ns % 10**9).astype("<u4").view(np.uint8).reshape(n, 4)
    for i, (pos_col, eff_col, scale) in enumerate(
        (("enc_l", "torque_l", 31.0), ("enc_r", "torque_r", 31.0))
    ):
        at = layout.position[0] + 8 * i
        payload[:, at : at + 8] = (cols[pos_col] / scale).astype("<f8").view(np.uint8).reshape(n, 8)
        at = layout.effort[0] + 8 * i
        payload[:, at : at + 8] = (cols[eff_col] * scale).astype("<f8").view(np.uint8).reshape(n, 8)
    vo_rows = np.flatnonzero(np.isfinite(cols["vo_x"]))
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1 << 20)
        w.start(profile="ros2", library="slipcli-bench")
        sj = w.register_schema("sensor_msgs/msg/JointState", "ros2msg", js_def.encode())
        so = w.register_schema("nav_msgs/msg/Odometry", "ros2msg", od_def.encode())
        cj = w.register_channel("/joint_states", "cdr", sj)
        co = w.register_channel("/vo/odom", "cdr", so)
        vo_set = set(vo_rows.tolist())
        for k in range(n):
            w.add_message(cj, int(ns[k]), payload[k].tobytes(), int(ns[k]))
            if k in vo_set:
                t = float(cols["t"][k])
                data = encode_od(odom_msg(t, cols["vo_x"][k], cols["vo_y"][k]))
                w.add_message(co, int(ns[k]), data, int(ns[k]))
        w.finish()
    return n


OTHER_TOPICS = (
    ("/imu", "sensor_msgs/msg/Imu"),
    ("/cmd_vel", "geometry_msgs/msg/Twist"),
    ("/wheel_torque_cmd", "std_msgs/msg/Float64MultiArray"),
    ("/odom", "nav_msgs/msg/Odometry"),
    ("/pose", "geometry_msgs/msg/PoseStamped"),
)


def write_mixed_bag(path: Path, cols: dict) -> int:
    """JointState (values of `cols`) and the five OTHER_TOPICS, all at every 1 kHz sample,
    interleaved in the order a recorder sees them (shuffled within each millisecond)."""
    from mcap_ros2._dynamic import serialize_dynamic

    n = cols["t"].size
    rng = np.random.default_rng(0)
    joint = _joint_payloads(cols)
    ns = np.round(cols["t"] * 1e9).astype(np.int64)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1 << 20)
        w.start(profile="ros2", library="slipcli-bench")
        name = "sensor_msgs/msg/JointState"
        channels = [w.register_channel("/joint_states", "cdr", _schema(w, name))]
        templates = [None]
        for topic, name in OTHER_TOPICS:
            channels.append(w.register_channel(topic, "cdr", _schema(w, name)))
            encode = serialize_dynamic(name, msgdef(name))[name]
            templates.append(encode(_zero_message(name)))
        imu = [topic for topic, _ in OTHER_TOPICS].index("/imu") + 1
        stamped = _stamped(np.frombuffer(templates[imu], dtype=np.uint8), ns)
        order = np.arange(len(channels))
        for k in range(n):
            rng.shuffle(order)
            t = int(ns[k])
            for i in order.tolist():
                data = joint[k] if i == 0 else (stamped[k] if i == imu else templates[i])
                w.add_message(channels[i], t, bytes(data), t)
        w.finish()
    return n * len(channels)


def _schema(w: Writer, name: str) -> int:
    return w.register_schema(name, "ros2msg", msgdef(name).encode())


def _zero_message(name: str) -> dict:
    """A message of type `name` with every field zero (mcap_ros2 fills missing fields)."""
    return {"data": [0.0, 0.0]} if name.endswith("Float64MultiArray") else {}


def _stamped(template: np.ndarray, ns: np.ndarray) -> np.ndarray:
    """One copy of a CDR message with a Header per stamp, header.stamp set (uint8 rows)."""
    n = ns.size
    payload = np.tile(template, (n, 1))
    payload[:, 4:8] = (ns // 10**9).astype("<i4").view(np.uint8).reshape(n, 4)
    payload[:, 8:12] = (ns % 10**9).astype("<u4").view(np.uint8).reshape(n, 4)
    return payload


def _joint_payloads(cols: dict) -> np.ndarray:
    """One CDR JointState payload per sample (rows of a uint8 array)."""
    from mcap_ros2._dynamic import serialize_dynamic

    name = "sensor_msgs/msg/JointState"
    encode = serialize_dynamic(name, msgdef(name))[name]
    template = np.frombuffer(encode(joint_msg(0.0, cols, 0)), dtype=np.uint8)
    layout = joint_layout(template.tobytes())
    n = cols["t"].size
    payload = np.tile(template, (n, 1))
    ns = np.round(cols["t"] * 1e9).astype(np.int64)
    payload[:, 4:8] = (ns // 10**9).astype("<i4").view(np.uint8).reshape(n, 4)
    payload[:, 8:12] = (ns % 10**9).astype("<u4").view(np.uint8).reshape(n, 4)
    for i, (pos_col, eff_col) in enumerate((("enc_l", "torque_l"), ("enc_r", "torque_r"))):
        at = layout.position[0] + 8 * i
        payload[:, at : at + 8] = (cols[pos_col] / 31.0).astype("<f8").view(np.uint8).reshape(n, 8)
        at = layout.effort[0] + 8 * i
        payload[:, at : at + 8] = (cols[eff_col] * 31.0).astype("<f8").view(np.uint8).reshape(n, 8)
    return payload


def mixed(minutes: float, repeat: int, tmp: Path) -> None:
    from slipcli.logs import open_log
    from slipcli.robot import Robot

    cols = hour_columns(minutes * 60)
    path = tmp / "mixed.mcap"
    start = time.perf_counter()
    records = write_mixed_bag(path, cols)
    written = time.perf_counter() - start
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        log = open_log(path, Robot())
        times.append(time.perf_counter() - start)
    read = statistics.median(times)
    error = float(np.max(np.abs(log.angle_l_rad - cols["enc_l"])))
    print(
        f"mixed bag, 6 topics at 1 kHz, {minutes:g} min: {records} records"
        f" ({path.stat().st_size / 1e6:.0f} MB zstd, written in {written:.0f} s);"
        f" open_log median {read:.2f} s ({records / read / 1e6:.2f} M records/s);"
        f" one hour at that rate: {read * 60 / minutes:.1f} s; angle error {error:.1e} rad"
    )
    with_imu = Robot(mcap=dataclasses.replace(Robot().mcap, imu_topic="/imu"))
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        log = open_log(path, with_imu)
        times.append(time.perf_counter() - start)
    imu = statistics.median(times)
    print(
        f"  the same with its 1 kHz /imu read too (mcap.imu_topic): median {imu:.2f} s"
        f" (+{imu - read:.2f} s for {log.imu.time_s.size} Imu messages)"
    )
    path.unlink()


def write_rosbags(folder: Path, cols: dict) -> tuple[Path, Path]:
    """The benchmark's JointState and VO messages as a ROS 2 sqlite3 bag folder and a ROS 1
    bag, written by rosbags (ROS 1 payloads converted from the CDR ones by rosbags)."""
    from mcap_ros2._dynamic import serialize_dynamic
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    joint = _joint_payloads(cols)
    ns = np.round(cols["t"] * 1e9).astype(np.int64).tolist()
    od_name = "nav_msgs/msg/Odometry"
    encode_od = serialize_dynamic(od_name, msgdef(od_name))[od_name]
    vo = {
        int(k): encode_od(odom_msg(float(cols["t"][k]), cols["vo_x"][k], cols["vo_y"][k]))
        for k in np.flatnonzero(np.isfinite(cols["vo_x"]))
    }
    js_name = "sensor_msgs/msg/JointState"
    ros2 = get_typestore(Stores.ROS2_HUMBLE)
    ros1 = get_typestore(Stores.ROS1_NOETIC)
    to_ros1 = get_typestore(Stores.EMPTY)  # ROS 1 types, ROS 2 Header: what CDR holds
    to_ros1.register(
        {**ros1.fielddefs, "std_msgs/msg/Header": ros2.fielddefs["std_msgs/msg/Header"]}
    )
    sqlite_bag, ros1_bag = folder / "humble", folder / "run.bag"
    with (
        Writer2(sqlite_bag, version=8, storage_plugin=StoragePlugin.SQLITE3) as w2,
        Writer1(ros1_bag) as w1,
    ):
        j2 = w2.add_connection("/joint_states", js_name, typestore=ros2)
        o2 = w2.add_connection("/vo/odom", od_name, typestore=ros2)
        j1 = w1.add_connection("/joint_states", js_name, typestore=ros1)
        o1 = w1.add_connection("/vo/odom", od_name, typestore=ros1)
        for k, t in enumerate(ns):
            data = joint[k].tobytes()
            w2.write(j2, t, data)
            w1.write(j1, t, to_ros1.cdr_to_ros1(data, js_name))
            if k in vo:
                w2.write(o2, t, vo[k])
                w1.write(o1, t, to_ros1.cdr_to_ros1(vo[k], od_name))
    return sqlite_bag, ros1_bag


def rosbags_rows(mcap: Path, cols: dict, repeat: int, tmp: Path) -> None:
    """open_log on the same messages as MCAP, ROS 2 sqlite3 and ROS 1 bag; and, for the
    sqlite3 bag, converting it to MCAP with rosbags.convert first (the other design)."""
    from rosbags.convert.converter import convert

    from slipcli.logs import open_log
    from slipcli.robot import Robot

    start = time.perf_counter()
    sqlite_bag, ros1_bag = write_rosbags(tmp, cols)
    print(f"rosbags wrote the sqlite3 and ROS 1 bags in {time.perf_counter() - start:.0f} s")
    reference = open_log(mcap, Robot())
    for name, path in (("MCAP", mcap), ("ROS 2 sqlite3", sqlite_bag), ("ROS 1", ros1_bag)):
        times = []
        for _ in range(repeat):
            start = time.perf_counter()
            log = open_log(path, Robot())
            times.append(time.perf_counter() - start)
        same = np.array_equal(log.angle_l_rad, reference.angle_l_rad) and np.array_equal(
            log.vo.x_m, reference.vo.x_m
        )
        size = sum(f.stat().st_size for f in ([path] if path.is_file() else path.iterdir()))
        n = log.time_s.size
        print(
            f"open_log {name} ({size / 1e6:.0f} MB): median {statistics.median(times):.2f} s"
            f" ({n / statistics.median(times) / 1e6:.2f} M msg/s); same as MCAP: {same}"
        )
    start = time.perf_counter()
    out = tmp / "converted"
    convert(
        srcs=[sqlite_bag],
        dst=out,
        dst_storage="mcap",
        dst_version=8,
        compress=None,
        compress_mode="file",
        default_typestore=None,
        typestore=None,
        exclude_topics=[],
        include_topics=["/joint_states", "/vo/odom"],
        exclude_msgtypes=[],
        include_msgtypes=[],
    )
    converted = time.perf_counter() - start
    start = time.perf_counter()
    open_log(out, Robot())
    print(
        f"  (rosbags.convert sqlite3 -> MCAP {converted:.2f} s, then open_log"
        f" {time.perf_counter() - start:.2f} s)"
    )


def ours(path: Path):
    sc = scan(path, {"/joint_states"})
    ch = sc.by_topic("/joint_states")
    return decode_joint_states(ch, sc.messages[ch.id], JOINTS)


def theirs(path: Path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    left, stamps = [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for item in reader.iter_decoded_messages(topics=["/joint_states"]):
            msg = item.decoded_message
            left.append(msg.position[0])
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    return np.array(left), np.array(stamps)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--mixed-minutes", type=float, default=10.0)
    parser.add_argument("--skip-e2e", action="store_true")
    parser.add_argument("--skip-rosbags", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.mixed_minutes > 0:
            mixed(args.mixed_minutes, args.repeat, Path(tmp))
        cols = hour_columns(args.minutes * 60)
        small = Path(tmp) / "small.mcap"
        n = write_bag(small, cols)
        print(f"bag: {n} JointState messages ({small.stat().st_size / 1e6:.0f} MB, zstd)")
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            series = ours(small)
            times.append(time.perf_counter() - start)
        fast = statistics.median(times)
        start = time.perf_counter()
        left, stamps = theirs(small)
        slow = time.perf_counter() - start
        same = np.array_equal(series.position["left_wheel_joint"], left) and np.array_equal(
            series.stamp_ns, stamps
        )
        print(
            f"slipcli fast path: {n / fast / 1e6:.2f} M msg/s (median {fast:.2f} s,"
            f" {series.fast_count} of {n} on the fast path)"
        )
        print(f"mcap_ros2 iter_decoded_messages: {n / slow / 1e3:.0f} k msg/s ({slow:.1f} s)")
        print(f"ratio {slow / fast:.0f}x; values identical: {same}")
        if not args.skip_rosbags:
            rosbags_rows(small, cols, args.repeat, Path(tmp))
        if args.skip_e2e:
            return
        hour = Path(tmp) / "hour.mcap"
        write_bag(hour, hour_columns(3600.0))
        size = hour.stat().st_size / 1e6
        print(
            f"slipcli estimate on the 1 h bag ({size:.0f} MB): "
            + time_estimate(hour, Path(tmp), args.repeat)
        )


if __name__ == "__main__":
    main()
