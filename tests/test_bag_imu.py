"""MCAP beyond the paper's two wheels: sensor_msgs/Imu, four wheel joints, planar truth, and a
simulated planar run that reads back from MCAP to the estimate its CSV gives."""

from __future__ import annotations

import numpy as np
import pytest
from bagtools import G, stamp, write_ros2_mcap
from conftest import simulated

from slipcli.errors import ConfigError, LogFormatError
from slipcli.estimation.run import Method, estimate
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.convert import log_from_columns
from slipcli.logs.mcap_imu import decode_imu
from slipcli.logs.mcap_records import scan
from slipcli.robot import Robot, load_robot, render_robot
from slipcli.sim.ros2_log import imu_msg

BIAS = 0.3  # accelerometer bias [m/s^2] of the hand-made IMU


@pytest.fixture(scope="module")
def cols():
    full = simulated(scenario="paper", seed=1)
    cut = {k: v[:6001] for k, v in full.items()}  # 6 s: rest, start, cruise
    t = cut["t"]
    cut["imu_ax"] = np.round(np.gradient(cut["gt_v"], t) + BIAS, 6)
    cut["imu_wz"] = np.round(0.01 * np.sin(t), 7)
    return cut


def _imu(t, c, k):
    return imu_msg(int(round(t * 1e9)), float(c["imu_ax"][k]), float(c["imu_wz"][k]))


def _robot(tmp_path, text: str) -> Robot:
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    return load_robot(path)


# --- the IMU --------------------------------------------------------------------------------


def test_imu_reads_as_the_csv_columns(tmp_path, cols):
    """The same IMU as a topic and as CSV columns: the same Imu, bias from the still rows."""
    path = write_ros2_mcap(tmp_path / "imu.mcap", cols, imu_msgs=_imu)
    got = open_log(path, Robot()).imu
    expected = log_from_columns("sim", Robot(), cols).imu
    np.testing.assert_allclose(got.time_s, expected.time_s, atol=1e-9)
    np.testing.assert_array_equal(got.accel_x_mps2, expected.accel_x_mps2)
    np.testing.assert_array_equal(got.gyro_z_rad_s, expected.gyro_z_rad_s)
    assert got.accel_bias_mps2 == expected.accel_bias_mps2
    assert abs(got.accel_bias_mps2 - BIAS) < 1e-9


def test_imu_fast_path_equals_the_general_decoder(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "imu.mcap", cols, imu_msgs=_imu)
    sc = scan(path, {"/imu/data"})
    ch = sc.by_topic("/imu/data")
    fast = decode_imu(ch, sc.messages[ch.id])
    slow = decode_imu(ch, sc.messages[ch.id], fast=False)
    assert fast.fast_count == cols["t"].size and slow.fast_count == 0
    for name in ("stamp_ns", "log_ns", "accel_x_mps2", "gyro_z_rad_s"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    np.testing.assert_array_equal(fast.accel_x_mps2, cols["imu_ax"])


def test_imu_of_another_frame_id_takes_the_general_decoder(tmp_path, cols):
    """Messages whose frame_id differs from the first's are laid out differently."""

    def mixed(t, c, k):
        msg = _imu(t, c, k)
        msg["header"]["frame_id"] = "imu" if k % 2 else "imu_link_long_name"
        return msg

    path = write_ros2_mcap(tmp_path / "imu.mcap", cols, imu_msgs=mixed)
    sc = scan(path, {"/imu/data"})
    ch = sc.by_topic("/imu/data")
    series = decode_imu(ch, sc.messages[ch.id])
    assert series.fast_count == (cols["t"].size + 1) // 2
    np.testing.assert_array_equal(series.gyro_z_rad_s, cols["imu_wz"])


def test_minus_one_covariance_marks_a_field_absent(tmp_path, cols):
    def gyro_only(t, c, k):
        return imu_msg(int(round(t * 1e9)), None, float(c["imu_wz"][k]))

    path = write_ros2_mcap(tmp_path / "gyro.mcap", cols, imu_msgs=gyro_only)
    imu = open_log(path, Robot()).imu
    assert np.isnan(imu.accel_x_mps2).all() and imu.accel_bias_mps2 == 0.0
    np.testing.assert_array_equal(imu.gyro_z_rad_s, cols["imu_wz"])


def test_imu_flagging_everything_absent_is_no_imu(tmp_path, cols):
    path = write_ros2_mcap(
        tmp_path / "none.mcap", cols, imu_msgs=lambda t, c, k: imu_msg(int(t * 1e9), None, None)
    )
    log = open_log(path, Robot())
    assert log.imu is None
    assert any(
        "every /imu/data message flags linear_acceleration and angular_velocity as absent"
        " (covariance[0] = -1); no IMU used" in w
        for w in log.warnings
    )


def test_nan_covariance_messages_are_skipped(tmp_path, cols):
    def some_nan(t, c, k):
        msg = _imu(t, c, k)
        if k in (10, 20, 30):
            msg["angular_velocity_covariance"] = [float("nan")] + [0.0] * 8
        return msg

    path = write_ros2_mcap(tmp_path / "nan.mcap", cols, imu_msgs=some_nan)
    log = open_log(path, Robot())
    assert log.imu.time_s.size == cols["t"].size - 3
    (warning,) = [w for w in log.warnings if "skipped" in w]
    assert warning.startswith(f"3 of {cols['t'].size} messages on '/imu/data' skipped")
    assert "message 10 (log time 0.010000 s): angular_velocity_covariance holds NaN" in warning


def test_imu_with_nan_covariance_everywhere_is_an_error(tmp_path, cols):
    def all_nan(t, c, k):
        msg = _imu(t, c, k)
        msg["linear_acceleration_covariance"] = [float("nan")] * 9
        return msg

    path = write_ros2_mcap(tmp_path / "nan.mcap", cols, imu_msgs=all_nan)
    with pytest.raises(
        LogFormatError,
        match=r"nan.mcap: topic '/imu/data', message 0 \(log time 0.000000 s\):"
        r" linear_acceleration_covariance holds NaN \(and all 6000 others\)"
        r" \(robot file: mcap.imu_topic; empty: no IMU\)$",
    ):
        open_log(path, Robot())
    # without the IMU the same file reads
    assert open_log(path, _robot(tmp_path, "mcap:\n  imu_topic: ''\n")).imu is None


def test_imu_reading_nan_without_the_flag_is_skipped(tmp_path, cols):
    def nan_gyro(t, c, k):
        msg = _imu(t, c, k)
        if k == 5:
            msg["angular_velocity"]["z"] = float("nan")
        return msg

    path = write_ros2_mcap(tmp_path / "nan.mcap", cols, imu_msgs=nan_gyro)
    log = open_log(path, Robot())
    assert any(
        "message 5 (log time 0.005000 s): angular_velocity.z is nan (covariance does not flag"
        " it absent)" in w
        for w in log.warnings
    )
    assert 0.005 not in log.imu.time_s.tolist()


def test_named_imu_topic_missing(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    with pytest.raises(
        LogFormatError,
        match=r"run.mcap: topic '/imu' not found \(robot file: mcap.imu_topic\); topics are:"
        r" /joint_states ",
    ):
        open_log(path, _robot(tmp_path, "mcap:\n  imu_topic: /imu\n"))
    assert open_log(path, Robot()).imu is None  # the default topic is optional


def test_imu_topic_of_another_type(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    with pytest.raises(
        LogFormatError,
        match=r"run.mcap: topic '/vo/odom' is nav_msgs/msg/Odometry, not sensor_msgs/msg/Imu"
        r" \(robot file: mcap.imu_topic\)$",
    ):
        open_log(path, _robot(tmp_path, "mcap:\n  imu_topic: /vo/odom\n"))


def test_json_imu_equals_cdr(tmp_path, cols):
    import json

    from mcap.writer import Writer

    from slipcli.logs.mcap_log import read_bag

    path = tmp_path / "json.mcap"
    cdr = write_ros2_mcap(tmp_path / "cdr.mcap", cols, imu_msgs=_imu)
    with open(path, "wb") as f:  # the CDR file's topics, plus the IMU as JSON
        w = Writer(f)
        w.start()
        ch = w.register_channel("/imu/data", "json", w.register_schema("", "jsonschema", b""))
        for k, t in enumerate(cols["t"].tolist()):
            ns = int(round(t * 1e9))
            msg = {
                "header": {"stamp": stamp(t)},
                "angular_velocity": {"z": cols["imu_wz"][k]},
                "linear_acceleration": {"x": cols["imu_ax"][k]},
            }
            w.add_message(ch, ns, json.dumps(msg).encode(), ns)
        w.finish()
    sc_json = scan(path, {"/imu/data"})
    got = decode_imu(sc_json.by_topic("/imu/data"), next(iter(sc_json.messages.values())))
    expected = read_bag(cdr, Robot()).imu
    np.testing.assert_array_equal(got.gyro_z_rad_s, expected.gyro_z_rad_s)
    np.testing.assert_array_equal(got.accel_x_mps2, expected.accel_x_mps2)


# --- four wheel joints ------------------------------------------------------------------------

FOUR = "mcap:\n  left_joint: [fl, rl]\n  right_joint: [fr, rr]\n"


def _four(t, c, k, drop=None):
    """Front and rear joints per side: positions +-d about the side's (averaged: the side's),
    efforts 30 / 70 % of the side's (summed: the side's)."""
    d = 0.01 * np.sin(3 * t)
    left, right = c["enc_l"][k] / G, c["enc_r"][k] / G
    tl, tr = c["torque_l"][k] * G, c["torque_r"][k] * G
    joints = {
        "fl": (left + d, 0.3 * tl),
        "fr": (right - d, 0.3 * tr),
        "rl": (left - d, 0.7 * tl),
        "rr": (right + d, 0.7 * tr),
    }
    names = [n for n in joints if n != drop]
    return {
        "header": {"stamp": stamp(t), "frame_id": "base_link"},
        "name": names,
        "position": [joints[n][0] for n in names],
        "velocity": [],
        "effort": [joints[n][1] for n in names],
    }


def test_four_wheel_joint_states_equal_the_two_wheel_log(tmp_path, cols):
    two = write_ros2_mcap(tmp_path / "two.mcap", cols)
    four = write_ros2_mcap(tmp_path / "four.mcap", cols, joint_msgs=_four)
    robot = _robot(tmp_path, FOUR)
    a = open_log(four, robot)
    b = open_log(two, Robot())
    np.testing.assert_allclose(a.angle_l_rad, b.angle_l_rad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.torque_r_nm, b.torque_r_nm, rtol=0, atol=1e-12)
    est_a = estimate(align(a, robot), robot, Method.B)
    est_b = estimate(align(b, Robot()), Robot(), Method.B)
    np.testing.assert_allclose(est_a.x_m, est_b.x_m, rtol=0, atol=1e-9)
    # one joint per side would be off by the front/rear difference
    front = open_log(four, _robot(tmp_path, "mcap:\n  left_joint: fl\n  right_joint: fr\n"))
    assert np.max(np.abs(front.angle_l_rad - b.angle_l_rad)) > 0.1


def test_four_wheel_robot_file_renders_lists(tmp_path):
    robot = _robot(tmp_path, FOUR)
    assert robot.mcap.left_joint == ("fl", "rl")
    assert "  left_joint: [fl, rl]  #" in render_robot(robot)


def test_four_wheel_missing_joint_lists_the_names(tmp_path, cols):
    path = write_ros2_mcap(
        tmp_path / "three.mcap", cols, joint_msgs=lambda t, c, k: _four(t, c, k, drop="rr")
    )
    with pytest.raises(
        LogFormatError,
        match=r"joint\(s\) 'rr' not in /joint_states \(robot file: mcap.left_joint/right_joint\);"
        r" joint names are: fl, fr, rl$",
    ):
        open_log(path, _robot(tmp_path, FOUR))


def test_four_wheel_joint_without_effort(tmp_path, cols):
    def no_rear_effort(t, c, k):
        msg = _four(t, c, k)
        msg["effort"] = msg["effort"][:2]  # fl, fr only
        return msg

    path = write_ros2_mcap(tmp_path / "eff.mcap", cols, joint_msgs=no_rear_effort)
    with pytest.raises(
        LogFormatError,
        match=r"/joint_states has no effort for the wheel joint\(s\) 'rl', 'rr'; give the torque"
        r" command topic in the robot file \(mcap.torque_topic\)",
    ):
        open_log(path, _robot(tmp_path, FOUR))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "mcap:\n  left_joint: [fl, rl]\n  right_joint: [fr, fl]\n",
            r":3: mcap.right_joint: 'fl' is also mcap.left_joint",
        ),
        (
            "mcap:\n  left_joint: [fl, fl]\n  right_joint: fr\n",
            r":2: mcap.left_joint: each driven wheel needs its own joint name",
        ),
        ("mcap:\n  right_joint: []\n", r":2: mcap.right_joint: expected a column name or a list"),
        (
            "mcap:\n  left_joint: [fl, rl]\n  truth_joint: rl\n",
            r":3: mcap.truth_joint: 'rl' is a driven wheel",
        ),
    ],
)
def test_four_wheel_mapping_conflicts(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        _robot(tmp_path, text)


def test_info_maps_four_joints_and_the_imu(tmp_path, cols):
    from slipcli.logs.info import log_info

    path = write_ros2_mcap(tmp_path / "four.mcap", cols, joint_msgs=_four, imu_msgs=_imu)
    inputs = log_info(path, _robot(tmp_path, FOUR))["inputs"]
    assert inputs["encoder_left"] == {
        "source": "/joint_states position['fl', 'rl'] (wheel side)",
        "status": "ok",
    }
    assert inputs["imu"] == {
        "source": "/imu/data linear_acceleration.x, angular_velocity.z",
        "status": "ok",
    }
    missing = log_info(path, _robot(tmp_path, "mcap:\n  left_joint: [fl, ml]\n"))["inputs"]
    assert missing["encoder_left"]["status"] == "MISSING joint; names are: fl, fr, rl, rr"
    plain = write_ros2_mcap(tmp_path / "plain.mcap", cols)
    assert log_info(plain, Robot())["inputs"]["imu"]["status"] == "absent (optional)"


def _ros_imu(store, ns: int, ax: float, wz: float, seq: int, frame: str = "imu_link"):
    t = store.types
    header_type = t["std_msgs/msg/Header"]
    stamp_ = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    extra = {"seq": seq} if "seq" in header_type.__dataclass_fields__ else {}
    vector = t["geometry_msgs/msg/Vector3"]
    return t["sensor_msgs/msg/Imu"](
        header=header_type(stamp=stamp_, frame_id=frame, **extra),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.array([-1.0] + [0.0] * 8),
        angular_velocity=vector(x=0.0, y=0.0, z=wz),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vector(x=ax, y=0.0, z=0.0),
        linear_acceleration_covariance=np.zeros(9),
    )


@pytest.mark.parametrize("kind", ["ros1", "ros1_two_frames", "sqlite"])
def test_imu_from_ros1_and_sqlite_bags_equals_mcap(tmp_path, cols, kind, monkeypatch):
    """ROS 1 Imu messages of one layout are converted to CDR in bulk: rosbags converts only
    the first (the template) and those of another layout (here every other frame_id)."""
    from bagtools import TYPESTORE as ROS2
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    mcap = write_ros2_mcap(tmp_path / "imu.mcap", cols, imu_msgs=_imu)
    expected = open_log(mcap, Robot())
    sc = scan(mcap, {"/joint_states"})
    joints = sc.messages[sc.by_topic("/joint_states").id]
    if kind.startswith("ros1"):
        store, path = get_typestore(Stores.ROS1_NOETIC), tmp_path / "run.bag"
        writer, serialize = Writer1(path), store.serialize_ros1
        cdr_to_ros1 = get_typestore(Stores.EMPTY)  # ROS 1 types with ROS 2's Header, as CDR
        cdr_to_ros1.register(
            {**store.fielddefs, "std_msgs/msg/Header": ROS2.fielddefs["std_msgs/msg/Header"]}
        )
    else:
        store, path = ROS2, tmp_path / "humble"
        writer = Writer2(path, version=8, storage_plugin=StoragePlugin.SQLITE3)
        serialize = store.serialize_cdr
    js_type, imu_type = "sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu"
    with writer:
        js = writer.add_connection("/joint_states", js_type, typestore=store)
        imu = writer.add_connection("/imu/data", imu_type, typestore=store)
        for k, (data, log_ns, _) in enumerate(joints.each()):
            raw = cdr_to_ros1.cdr_to_ros1(data, js_type) if kind != "sqlite" else data
            writer.write(js, log_ns, raw)
            frame = "imu" if kind == "ros1_two_frames" and k % 2 else "imu_link"
            ax, wz = float(cols["imu_ax"][k]), float(cols["imu_wz"][k])
            writer.write(
                imu, log_ns, serialize(_ros_imu(store, log_ns, ax, wz, k, frame), imu_type)
            )
    from rosbags.typesys.store import Typestore

    converted = []
    original = Typestore.ros1_to_cdr

    def counted(self, raw, typename):
        converted.append(typename)
        return original(self, raw, typename)

    monkeypatch.setattr(Typestore, "ros1_to_cdr", counted)
    got = open_log(path, Robot())
    if kind.startswith("ros1"):
        one_by_one = 1 + (cols["t"].size // 2 if kind == "ros1_two_frames" else 0)
        assert converted.count(imu_type) == one_by_one
    np.testing.assert_array_equal(got.imu.time_s, expected.imu.time_s)
    np.testing.assert_array_equal(got.imu.accel_x_mps2, expected.imu.accel_x_mps2)
    np.testing.assert_array_equal(got.imu.gyro_z_rad_s, expected.imu.gyro_z_rad_s)
    assert got.imu.accel_bias_mps2 == expected.imu.accel_bias_mps2


def test_imu_layout_reads_back_to_back_and_scattered_payloads_alike(tmp_path, cols):
    """Payloads next to each other are read as rows of one block, others gathered."""
    from slipcli.logs.mcap_cdr import imu_layout

    path = write_ros2_mcap(tmp_path / "imu.mcap", cols, imu_msgs=_imu)
    sc = scan(path, {"/imu/data"})
    (group, *_) = sc.messages[sc.by_topic("/imu/data").id].groups
    spans = zip(group.offsets.tolist(), group.lengths.tolist(), strict=True)
    payloads = [group.buf[o : o + n].tobytes() for o, n in spans]
    layout = imu_layout(payloads[0])
    packed = np.frombuffer(b"".join(payloads), dtype=np.uint8)
    size = len(payloads[0])
    spread = np.frombuffer(b"".join(p + b"\x07" * 5 for p in payloads), dtype=np.uint8)
    a = layout.read(packed, np.arange(len(payloads)) * size)
    b = layout.read(spread, np.arange(len(payloads)) * (size + 5))
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])
    np.testing.assert_array_equal(a["gyro_z"], cols["imu_wz"][: len(payloads)])


def test_imu_topic_without_messages(tmp_path, cols):
    """A recorder subscribed to the IMU that never published: the default topic is
    optional (a warning), a named one is not."""
    from bagtools import joint_msg, msgdef
    from mcap.writer import Writer
    from mcap_ros2._dynamic import serialize_dynamic

    js_type, imu_type = "sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu"
    encode = serialize_dynamic(js_type, msgdef(js_type))[js_type]
    path = tmp_path / "silent.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        js = w.register_channel(
            "/joint_states", "cdr", w.register_schema(js_type, "ros2msg", msgdef(js_type).encode())
        )
        imu = w.register_schema(imu_type, "ros2msg", msgdef(imu_type).encode())
        for topic in ("/imu/data", "/imu"):  # channels without messages
            w.register_channel(topic, "cdr", imu)
        for k, t in enumerate(cols["t"].tolist()):
            ns = int(round(t * 1e9))
            w.add_message(js, ns, encode(joint_msg(t, cols, k)), ns)
        w.finish()
    log = open_log(path, Robot())
    assert log.imu is None
    assert any(
        w.endswith("no messages on /imu/data (robot file: mcap.imu_topic); no IMU used")
        for w in log.warnings
    )
    with pytest.raises(
        LogFormatError, match=r"silent.mcap: no messages on /imu \(robot file: mcap.imu_topic\)$"
    ):
        open_log(path, _robot(tmp_path, "mcap:\n  imu_topic: /imu\n"))


def test_gather_slices_copies_the_slices_and_refuses_outside_ones():
    from slipcli.logs.mcap_walk import gather_slices

    buf = np.arange(20, dtype=np.uint8)
    got = gather_slices(buf, np.array([15, 2, 7]), np.array([3, 0, 2]))
    np.testing.assert_array_equal(got, [15, 16, 17, 7, 8])
    with pytest.raises(IndexError, match="a slice lies outside the buffer"):
        gather_slices(buf, np.array([18]), np.array([3]))
