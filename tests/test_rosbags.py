"""ROS 2 sqlite3 bags and ROS 1 bags, written with rosbags' own writers from a simulated log
and read back: the estimate must equal the one from the same data as MCAP and as CSV."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest
from bagtools import G, write_ros2_mcap
from conftest import aligned_from, simulated
from rosbags.typesys import Stores, get_typestore

from slipcli.errors import LogFormatError
from slipcli.estimation.run import Method, estimate
from slipcli.logs import SUPPORTED, open_log
from slipcli.logs.align import align
from slipcli.logs.info import format_info, log_info
from slipcli.robot import Robot, load_robot

ROS1 = get_typestore(Stores.ROS1_NOETIC)
ROS2 = get_typestore(Stores.ROS2_HUMBLE)
JOINTS = ("left_wheel_joint", "right_wheel_joint")


@pytest.fixture(scope="module")
def cols():
    full = simulated(scenario="paper", seed=1)
    return {k: v[:6001] for k, v in full.items()}  # 6 s: rest, start, cruise


@pytest.fixture(scope="module")
def csv_estimate(cols):
    robot = Robot()
    return estimate(aligned_from(cols), robot, Method.B)


def _header(store, ns: int, frame: str, seq: int):
    t = store.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    header = store.types["std_msgs/msg/Header"]
    if "seq" in header.__dataclass_fields__:
        return header(seq=seq, stamp=t, frame_id=frame)
    return header(stamp=t, frame_id=frame)


def _joint_state(store, ns: int, cols: dict, k: int, names=JOINTS):
    return store.types["sensor_msgs/msg/JointState"](
        header=_header(store, ns, "base_link", k),
        name=list(names),
        # the arithmetic of bagtools.joint_msg, so values are bit-identical to its MCAP
        position=np.array([cols["enc_l"][k] * (1 / G), cols["enc_r"][k] * (1 / G)]),
        velocity=np.array([], dtype=np.float64),
        effort=np.array([cols["torque_l"][k] / (1 / G), cols["torque_r"][k] / (1 / G)]),
    )


def _odometry(store, ns: int, x: float, y: float, yaw: float, seq: int):
    t = store.types
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=t["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
        ),
    )
    zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return t["nav_msgs/msg/Odometry"](
        header=_header(store, ns, "odom", seq),
        child_frame_id="base_link",
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
            covariance=np.zeros(36),
        ),
    )


def _write(writer, store, serialize, cols: dict, names=JOINTS, extra_topic: bool = False):
    """JointState on /joint_states at every sample, Odometry on /vo/odom at VO rows."""
    js_type, od_type = "sensor_msgs/msg/JointState", "nav_msgs/msg/Odometry"
    js = writer.add_connection("/joint_states", js_type, typestore=store)
    od = writer.add_connection("/vo/odom", od_type, typestore=store)
    cmd = writer.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=store)
    vo_rows = set(np.flatnonzero(np.isfinite(cols["vo_x"])).tolist())
    for k, t in enumerate(cols["t"].tolist()):
        ns = int(round(t * 1e9))
        writer.write(js, ns, serialize(_joint_state(store, ns, cols, k, names), js_type))
        if k in vo_rows:
            msg = _odometry(store, ns, cols["vo_x"][k], cols["vo_y"][k], cols["vo_yaw"][k], k)
            writer.write(od, ns, serialize(msg, od_type))
    if extra_topic:
        zero = store.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = store.types["geometry_msgs/msg/Twist"](linear=zero, angular=zero)
        writer.write(cmd, 0, serialize(twist, "geometry_msgs/msg/Twist"))


def write_sqlite_bag(folder, cols: dict, **kwargs):
    """A ROS 2 bag folder (metadata.yaml + .db3), sqlite3 storage, as Humble records it."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(folder, version=8, storage_plugin=StoragePlugin.SQLITE3) as writer:
        _write(writer, ROS2, ROS2.serialize_cdr, cols, **kwargs)
    return folder


def write_ros1_bag(path, cols: dict, **kwargs):
    from rosbags.rosbag1 import Writer

    with Writer(path) as writer:
        _write(writer, ROS1, ROS1.serialize_ros1, cols, **kwargs)
    return path


@pytest.fixture(scope="module")
def bags(tmp_path_factory, cols):
    root = tmp_path_factory.mktemp("bags")
    return {
        "sqlite": write_sqlite_bag(root / "humble", cols),
        "ros1": write_ros1_bag(root / "run.bag", cols),
        "mcap": write_ros2_mcap(root / "run.mcap", cols),
    }


def _estimate(path, robot=None):
    robot = robot or Robot()
    return estimate(align(open_log(path, robot), robot), robot, Method.B)


@pytest.mark.parametrize("kind", ["sqlite", "db3", "ros1"])
def test_estimate_equals_mcap_and_csv(bags, kind, csv_estimate):
    path = bags["sqlite"] / "humble.db3" if kind == "db3" else bags[kind]
    got = _estimate(path)
    want = _estimate(bags["mcap"])
    np.testing.assert_array_equal(got.x_m, want.x_m)
    np.testing.assert_array_equal(got.v_mps, want.v_mps)
    np.testing.assert_allclose(got.x_m, csv_estimate.x_m, atol=1e-9)
    np.testing.assert_allclose(got.update_fdr_n, csv_estimate.update_fdr_n, atol=1e-6)


@pytest.mark.parametrize("kind", ["sqlite", "ros1"])
def test_log_matches_mcap_sample_for_sample(bags, kind):
    got, want = open_log(bags[kind], Robot()), open_log(bags["mcap"], Robot())
    assert got.start_ns == want.start_ns
    np.testing.assert_array_equal(got.time_s, want.time_s)
    np.testing.assert_array_equal(got.angle_l_rad, want.angle_l_rad)
    np.testing.assert_array_equal(got.torque_r_nm, want.torque_r_nm)
    np.testing.assert_array_equal(got.vo.x_m, want.vo.x_m)
    np.testing.assert_array_equal(got.vo.time_s, want.vo.time_s)
    assert got.source == str(bags[kind])


def test_bag_files_are_supported_suffixes():
    assert ".bag" in SUPPORTED and ".db3" in SUPPORTED


@pytest.mark.parametrize("kind", ["sqlite", "ros1"])
def test_missing_topic_lists_every_topic(bags, kind, tmp_path):
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text("mcap:\n  joint_topic: /wheels\n")
    path = bags[kind]
    with pytest.raises(LogFormatError, match=r"topic '/wheels' not found") as err:
        open_log(path, load_robot(robot_file))
    text = str(err.value)
    assert text.startswith(f"{path}: ")
    # topics that are not read are listed too, with their counts
    assert "/cmd_vel (geometry_msgs/msg/Twist, cdr, 0 msgs)" in text
    assert "/joint_states (sensor_msgs/msg/JointState, cdr, 6001 msgs)" in text


@pytest.mark.parametrize("writer", [write_sqlite_bag, write_ros1_bag])
def test_missing_joint_lists_joints(tmp_path, cols, writer):
    short = {k: v[:50] for k, v in cols.items()}
    path = writer(
        tmp_path / ("x.bag" if writer is write_ros1_bag else "x"),
        short,
        names=("left_wheel", "right_wheel"),
    )
    with pytest.raises(
        LogFormatError,
        match=r"joint\(s\) 'left_wheel_joint', 'right_wheel_joint' not in /joint_states"
        r" .*joint names are: left_wheel, right_wheel$",
    ) as err:
        open_log(path, Robot())
    assert str(err.value).startswith(f"{path}: ")


def test_corrupt_db3_names_the_file(tmp_path, bags):
    bad = tmp_path / "broken.db3"
    data = (bags["sqlite"] / "humble.db3").read_bytes()
    bad.write_bytes(b"\0" * 4096 + data[4096:])  # the SQLite header page overwritten
    with pytest.raises(LogFormatError, match=r"^.*broken\.db3: cannot read the ROS 2 bag") as err:
        open_log(bad, Robot())
    assert "\n" not in str(err.value)


def test_garbage_db3_in_bag_folder(tmp_path, bags):
    folder = tmp_path / "bag"
    folder.mkdir()
    (folder / "metadata.yaml").write_bytes((bags["sqlite"] / "metadata.yaml").read_bytes())
    (folder / "humble.db3").write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(LogFormatError, match=r"^.*bag: cannot read the ROS 2 bag \(sqlite3\)"):
        open_log(folder, Robot())


def test_truncated_ros1_bag_names_the_file(tmp_path, bags):
    data = bags["ros1"].read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(
        LogFormatError, match=r"^.*cut\.bag: cannot read the ROS 1 bag: .*index.*`rosbag reindex`"
    ) as err:
        open_log(cut, Robot())
    assert "\n" not in str(err.value)


def test_not_a_bag(tmp_path):
    fake = tmp_path / "fake.bag"
    fake.write_text("hello\n")
    with pytest.raises(LogFormatError, match=r"fake\.bag: cannot read the ROS 1 bag: .*magic"):
        open_log(fake, Robot())


def test_empty_sqlite_database(tmp_path):
    path = tmp_path / "empty.db3"
    sqlite3.connect(path).execute("create table t (x)").connection.close()
    with pytest.raises(LogFormatError, match=r"empty\.db3: cannot read the ROS 2 bag"):
        open_log(path, Robot())


@pytest.mark.parametrize("kind", ["sqlite", "ros1"])
def test_info_lists_topics_counts_and_joints(bags, kind, cols):
    info = log_info(bags[kind], Robot())
    assert info["kind"] == ("ROS 1 bag" if kind == "ros1" else "ROS 2 bag (sqlite3)")
    assert info["duration_s"] == pytest.approx(6.0, abs=1e-9)
    assert info["topics"]["/joint_states"]["count"] == 6001
    assert info["topics"]["/vo/odom"]["count"] == int(np.isfinite(cols["vo_x"]).sum())
    assert info["topics"]["/cmd_vel"]["count"] == 0
    assert info["joint_names"] == list(JOINTS)
    assert info["inputs"]["encoder_left"]["status"] == "ok"
    assert info["inputs"]["vo"]["status"] == "ok"
    text = format_info(info)
    assert "/joint_states" in text and "6001" in text


def test_batch_finds_ros1_and_sqlite_bags(bags, tmp_path):
    from slipcli.batch import discover

    root = tmp_path / "runs"
    root.mkdir()
    (root / "a.bag").write_bytes(bags["ros1"].read_bytes())
    folder = root / "b"
    folder.mkdir()
    for f in bags["sqlite"].iterdir():
        (folder / f.name).write_bytes(f.read_bytes())
    # the bag folder is one log; its .db3 is not found again on its own
    assert discover(root) == [root / "a.bag", folder]


def test_ros1_joint_states_of_two_layouts(tmp_path, cols):
    """Every third message names a third joint: those take rosbags' converter, the rest the
    bulk byte move; both give the values of an all-alike bag."""
    from rosbags.rosbag1 import Writer

    short = {k: v[:300] for k, v in cols.items()}
    plain = write_ros1_bag(tmp_path / "plain.bag", short)
    path = tmp_path / "mixed.bag"
    js_type = "sensor_msgs/msg/JointState"
    with Writer(path) as writer:
        conn = writer.add_connection("/joint_states", js_type, typestore=ROS1)
        for k, t in enumerate(short["t"].tolist()):
            ns = int(round(t * 1e9))
            msg = _joint_state(ROS1, ns, short, k)
            if k % 3 == 1:
                msg.name.append("caster")
                msg.position = np.append(msg.position, 7.0)
                msg.effort = np.append(msg.effort, 0.5)
            writer.write(conn, ns, ROS1.serialize_ros1(msg, js_type))
    got, want = open_log(path, Robot()), open_log(plain, Robot())
    assert got.time_s.size == 300
    np.testing.assert_array_equal(got.time_s, want.time_s)
    np.testing.assert_array_equal(got.angle_r_rad, want.angle_r_rad)
    np.testing.assert_array_equal(got.torque_l_nm, want.torque_l_nm)
