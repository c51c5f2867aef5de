"""MCAP and ROS 2 bags, written with the real writer libraries and read back."""

from __future__ import annotations

import numpy as np
import pytest
from bagtools import joint_msg, write_json_mcap, write_ros2_mcap, write_rosbag2
from conftest import aligned_from, simulated
from mcap.writer import CompressionType

from slipcli.errors import LogFormatError
from slipcli.estimation.run import Method, estimate
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.mcap_decode import decode_joint_states
from slipcli.logs.mcap_records import scan
from slipcli.robot import Robot, load_robot


@pytest.fixture(scope="module")
def cols():
    full = simulated(scenario="paper", seed=1)
    return {k: v[:6001] for k, v in full.items()}  # 6 s: rest, start, cruise


@pytest.fixture(scope="module")
def csv_estimate(cols):
    robot = Robot()
    return estimate(aligned_from(cols), robot, Method.B)


def _estimate(path, robot=None):
    robot = robot or Robot()
    return estimate(align(open_log(path, robot), robot), robot, Method.B)


def _same(a, b, atol=1e-9):
    np.testing.assert_allclose(a.x_m, b.x_m, atol=atol)
    np.testing.assert_allclose(a.v_mps, b.v_mps, atol=atol)
    np.testing.assert_allclose(a.update_fdr_n, b.update_fdr_n, atol=1e-6)


@pytest.mark.parametrize(
    "compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE]
)
def test_ros2_mcap_matches_csv(tmp_path, cols, csv_estimate, compression):
    path = write_ros2_mcap(tmp_path / "run.mcap", cols, compression=compression)
    _same(_estimate(path), csv_estimate)


def test_motor_side_joints_identical(tmp_path, cols, csv_estimate):
    path = write_ros2_mcap(tmp_path / "run.mcap", cols, side="motor")
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text("mcap:\n  joint_side: motor\n")
    _same(_estimate(path, load_robot(robot_file)), csv_estimate, atol=1e-12)


def test_rosbag2_folder_matches_csv(tmp_path, cols):
    folder = write_rosbag2(tmp_path / "bag", cols)
    assert (folder / "metadata.yaml").exists()
    robot = Robot()
    no_vo = {k: v for k, v in cols.items() if not k.startswith("vo_")}
    expected = estimate(aligned_from(no_vo), robot, Method.A)
    got = estimate(align(open_log(folder, robot), robot), robot, Method.A)
    np.testing.assert_allclose(got.x_m, expected.x_m, atol=1e-9)


def test_json_foxglove_mcap_matches_csv(tmp_path, cols, csv_estimate):
    path = write_json_mcap(tmp_path / "run.mcap", cols)
    _same(_estimate(path), csv_estimate)


def test_fast_path_values_identical_to_mcap_ros2(tmp_path, cols):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    sc = scan(path, {"/joint_states"})
    ch = sc.by_topic("/joint_states")
    series = decode_joint_states(ch, sc.messages[ch.id], ["left_wheel_joint", "right_wheel_joint"])
    assert series.fast_count == cols["t"].size  # every message took the fast path
    with open(path, "rb") as f:
        decoded = [
            m.decoded_message
            for m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/joint_states"]
            )
        ]
    np.testing.assert_array_equal(
        series.position["left_wheel_joint"], [m.position[0] for m in decoded]
    )
    np.testing.assert_array_equal(
        series.effort["right_wheel_joint"], [m.effort[1] for m in decoded]
    )
    np.testing.assert_array_equal(
        series.stamp_ns, [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in decoded]
    )


def test_two_layouts_fast_path_refuses_the_other(tmp_path, cols):
    def mixed(t, c, k):
        if k % 7 == 3:  # another layout: a longer frame_id and an extra joint first
            msg = joint_msg(
                t,
                c,
                k,
                names=("caster", "left_wheel_joint", "right_wheel_joint"),
                frame="base_footprint_long",
            )
            msg["position"] = [0.5, *msg["position"]]
            msg["effort"] = [0.0, *msg["effort"]]
            return msg
        return joint_msg(t, c, k)

    path = write_ros2_mcap(tmp_path / "mixed.mcap", cols, joint_msgs=mixed)
    sc = scan(path, {"/joint_states"})
    ch = sc.by_topic("/joint_states")
    series = decode_joint_states(ch, sc.messages[ch.id], ["left_wheel_joint", "right_wheel_joint"])
    n = cols["t"].size
    assert series.fast_count == n - len(range(3, n, 7))
    slow = decode_joint_states(
        ch, sc.messages[ch.id], ["left_wheel_joint", "right_wheel_joint"], fast=False
    )
    assert slow.fast_count == 0
    for joint in ("left_wheel_joint", "right_wheel_joint"):
        np.testing.assert_array_equal(series.position[joint], slow.position[joint])
        np.testing.assert_array_equal(series.effort[joint], slow.effort[joint])
    np.testing.assert_allclose(series.position["left_wheel_joint"], cols["enc_l"] / 31.0)


def test_torque_from_its_own_topic(tmp_path, cols, csv_estimate):
    def no_effort(t, c, k):
        msg = joint_msg(t, c, k, side="motor")
        msg["effort"] = []
        return msg

    path = write_ros2_mcap(tmp_path / "cmd.mcap", cols, joint_msgs=no_effort, torque_topic=True)
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text(
        "mcap:\n  joint_side: motor\n  torque_topic: /wheel_torque_cmd\n"
        "  torque_side: motor\n  time_source: log\n"
    )
    _same(_estimate(path, load_robot(robot_file)), csv_estimate, atol=1e-9)


def test_truncated_file_reads_what_is_intact(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "full.mcap", cols, chunk_size=64 * 1024)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    log = open_log(cut, Robot())
    assert any("cut off" in w and "lost the last" in w for w in log.warnings)
    assert 0.4 * cols["t"].size < log.time_s.size < 0.7 * cols["t"].size


def test_log_time_option(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "jitter.mcap", cols, log_jitter_ns=300_000)
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text("mcap:\n  time_source: log\n")
    by_log = open_log(path, load_robot(robot_file))
    by_header = open_log(path, Robot())
    np.testing.assert_allclose(by_header.time_s, cols["t"], atol=1e-9)
    assert 0 < np.max(by_log.time_s - cols["t"]) <= 3e-4


def test_missing_topic_lists_topics(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text("mcap:\n  joint_topic: /wheels\n")
    with pytest.raises(
        LogFormatError,
        match=r"topic '/wheels' not found .* topics are:"
        r" /joint_states \(sensor_msgs/msg/JointState, cdr, 6001 msgs\);"
        r" /vo/odom \(nav_msgs/msg/Odometry, cdr, 7 msgs\)",
    ):
        open_log(path, load_robot(robot_file))


def test_wrong_joint_names_list_the_names(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text("mcap:\n  left_joint: wheel_left\n")
    with pytest.raises(
        LogFormatError,
        match=r"joint\(s\) 'wheel_left' not in /joint_states .*"
        r" joint names are: left_wheel_joint, right_wheel_joint",
    ):
        open_log(path, load_robot(robot_file))


def test_empty_joint_arrays(tmp_path, cols):
    def empty(t, c, k):
        msg = joint_msg(t, c, k)
        if k < 100:
            msg["position"], msg["effort"] = [], []
        return msg

    path = write_ros2_mcap(tmp_path / "empty.mcap", cols, joint_msgs=empty)
    log = open_log(path, Robot())
    assert any("100 /joint_states message(s) lack position values" in w for w in log.warnings)
    assert log.time_s.size == cols["t"].size - 100


def test_out_of_order_messages_are_sorted(tmp_path, cols):
    order = np.arange(cols["t"].size)
    order[[50, 51]] = order[[51, 50]]
    path = write_ros2_mcap(
        tmp_path / "ooo.mcap",
        cols,
        joint_msgs=lambda t, c, k: joint_msg(c["t"][order[k]], c, order[k]),
    )
    log = open_log(path, Robot())
    assert any("out of time order; sorted" in w for w in log.warnings)
    np.testing.assert_allclose(log.time_s, cols["t"], atol=1e-9)


def test_unsupported_encoding(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "proto.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("sensor_msgs.JointState", "protobuf", b"")
        channel = w.register_channel("/joint_states", "protobuf", schema)
        w.add_message(channel, 1, b"\x00", 1)
        w.finish()
    with pytest.raises(
        LogFormatError, match=r"message encoding 'protobuf' .* slipcli decodes: cdr"
    ):
        open_log(path, Robot())


def test_not_an_mcap(tmp_path):
    path = tmp_path / "fake.mcap"
    path.write_text("t,torque_l\n0,0\n")
    with pytest.raises(LogFormatError, match=r"not an MCAP file"):
        open_log(path, Robot())


def test_folder_without_metadata(tmp_path):
    with pytest.raises(LogFormatError, match=r"without metadata.yaml"):
        open_log(tmp_path, Robot())


def test_info_uses_summary_and_maps_inputs(tmp_path, cols):
    from click.testing import CliRunner

    from slipcli.cli import cli

    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    result = CliRunner().invoke(cli, ["info", str(path), "--json"])
    assert result.exit_code == 0, result.output
    import json

    info = json.loads(result.output)
    assert info["topics"]["/joint_states"]["count"] == cols["t"].size
    assert info["topics"]["/joint_states"]["type"] == "sensor_msgs/msg/JointState"
    assert abs(info["topics"]["/joint_states"]["rate_hz"] - 1000) < 1
    assert info["joint_names"] == ["left_wheel_joint", "right_wheel_joint"]
    assert info["inputs"]["encoder_left"]["status"] == "ok"
    (tmp_path / "r.yaml").write_text("mcap:\n  left_joint: nope\n")
    text = CliRunner().invoke(cli, ["info", str(path), "--robot", str(tmp_path / "r.yaml")]).output
    assert "MISSING joint; names are: left_wheel_joint, right_wheel_joint" in text


def test_info_on_truncated_file_scans(tmp_path, cols):
    from slipcli.logs.info import log_info

    path = write_ros2_mcap(tmp_path / "full.mcap", cols, chunk_size=64 * 1024)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    info = log_info(cut, Robot())
    assert "no summary" in info["note"]
    assert 0 < info["topics"]["/joint_states"]["count"] < cols["t"].size


def test_estimate_mcap_and_tum_outputs(tmp_path, cols):
    from click.testing import CliRunner
    from mcap.reader import make_reader

    from slipcli.cli import cli

    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    result = CliRunner().invoke(
        cli,
        [
            "estimate",
            str(path),
            "--mcap-out",
            str(tmp_path / "o.mcap"),
            "--tum",
            str(tmp_path / "o.tum"),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    tum = np.loadtxt(tmp_path / "o.tum")
    assert tum.shape == (cols["t"].size, 8)
    np.testing.assert_allclose(tum[:, 0], cols["t"], atol=1e-6)
    with open(tmp_path / "o.mcap", "rb") as f:
        reader = make_reader(f)
        topics = {c.topic: c for c in reader.get_summary().channels.values()}
        assert set(topics) == {"/slipcli/pose", "/slipcli/state", "/slipcli/path"}
        times = [m.log_time for _, c, m in reader.iter_messages(topics=["/slipcli/pose"])]
    input_ns = set(np.round(cols["t"] * 1e9).astype(np.int64).tolist())
    assert len(times) > 100 and set(times) <= input_ns  # the input's own time stamps
    # an existing output is not overwritten without --force
    again = CliRunner().invoke(
        cli, ["estimate", str(path), "--tum", str(tmp_path / "o.tum"), "--out", str(tmp_path / "x")]
    )
    assert again.exit_code == 2 and "o.tum: already exists" in again.output


def test_simulate_to_mcap_round_trip(tmp_path):
    from click.testing import CliRunner

    from slipcli.cli import cli

    for name in ("sim.mcap", "sim.csv"):
        result = CliRunner().invoke(cli, ["simulate", str(tmp_path / name), "--seed", "4"])
        assert result.exit_code == 0, result.output
    robot = Robot()
    from_mcap = open_log(tmp_path / "sim.mcap", robot)
    from_csv = open_log(tmp_path / "sim.csv", robot)
    assert from_mcap.truth is not None and from_mcap.truth.v_mps is not None
    a = estimate(align(from_mcap, robot), robot, Method.B)
    b = estimate(align(from_csv, robot), robot, Method.B)
    np.testing.assert_allclose(a.x_m, b.x_m, atol=1e-6)
    truth_end = np.interp(a.time_s[-1], from_mcap.truth.time_s, from_mcap.truth.x_m)
    assert abs(truth_end - from_csv.truth.x_m[-1]) < 1e-3


def test_posestamped_vo_and_jointstate_truth(tmp_path, cols):
    """VO as geometry_msgs/PoseStamped, truth from the undriven wheel's JointState."""
    from bagtools import msgdef, stamp
    from mcap_ros2.writer import Writer

    r_truth = 0.04
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        js = w.register_msgdef("sensor_msgs/msg/JointState", msgdef("sensor_msgs/msg/JointState"))
        ps = w.register_msgdef(
            "geometry_msgs/msg/PoseStamped", msgdef("geometry_msgs/msg/PoseStamped")
        )
        for k, t in enumerate(cols["t"].tolist()):
            ns = int(round(t * 1e9))
            w.write_message(
                "/joint_states", js, joint_msg(t, cols, k), log_time=ns, publish_time=ns
            )
            w.write_message(
                "/caster",
                js,
                {
                    "header": {"stamp": stamp(t), "frame_id": ""},
                    "name": ["caster_joint"],
                    "position": [cols["gt_x"][k] / r_truth],
                    "velocity": [],
                    "effort": [],
                },
                log_time=ns,
                publish_time=ns,
            )
            if np.isfinite(cols["vo_x"][k]):
                w.write_message(
                    "/cam/pose",
                    ps,
                    {
                        "header": {"stamp": stamp(t), "frame_id": "map"},
                        "pose": {
                            "position": {"x": cols["vo_x"][k], "y": cols["vo_y"][k], "z": 0.0},
                            "orientation": {  # VO yaw: the planar layer reads it
                                "x": 0.0,
                                "y": 0.0,
                                "z": float(np.sin(0.5 * cols["vo_yaw"][k])),
                                "w": float(np.cos(0.5 * cols["vo_yaw"][k])),
                            },
                        },
                    },
                    log_time=ns,
                    publish_time=ns,
                )
        w.finish()
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text(
        "mcap:\n  vo_topic: /cam/pose\n  truth_topic: /caster\n"
        "  truth_joint: caster_joint\n  truth_wheel_radius_m: 0.04\n"
    )
    robot = load_robot(robot_file)
    log = open_log(path, robot)
    rows = np.isfinite(cols["vo_x"])
    np.testing.assert_allclose(log.vo.x_m, cols["vo_x"][rows])
    np.testing.assert_allclose(log.truth.x_m, cols["gt_x"] - cols["gt_x"][0], atol=1e-9)
    est = estimate(align(log, robot), robot, Method.B)
    expected = estimate(aligned_from(cols), Robot(), Method.B)
    np.testing.assert_allclose(est.x_m, expected.x_m, atol=1e-9)


def test_epoch_stamps_keep_precision(tmp_path, cols, csv_estimate):
    """ROS stamps are epoch nanoseconds: times are kept relative, outputs absolute."""
    from click.testing import CliRunner

    from slipcli.cli import cli

    epoch = 1_765_000_000 * 10**9
    path = write_ros2_mcap(tmp_path / "epoch.mcap", cols, offset_ns=epoch)
    log = open_log(path, Robot())
    assert log.start_ns == epoch
    _same(_estimate(path), csv_estimate)
    result = CliRunner().invoke(
        cli, ["estimate", str(path), "--tum", str(tmp_path / "o.tum"), "--out", str(tmp_path / "o")]
    )
    assert result.exit_code == 0, result.output
    tum = np.loadtxt(tmp_path / "o.tum")
    np.testing.assert_allclose(tum[:, 0] - epoch * 1e-9, cols["t"], atol=1e-6)


@pytest.mark.parametrize("what", ["truth", "imu"])
def test_a_chosen_truth_or_imu_topic_that_is_absent_is_refused(tmp_path, cols, what):
    """The default truth and IMU topics are optional; one the robot file names must exist:
    the error names the key and lists the log's topics."""
    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text(f"mcap:\n  {what}_topic: /nowhere\n")
    with pytest.raises(
        LogFormatError,
        match=rf"run\.mcap: topic '/nowhere' not found \(robot file: mcap\.{what}_topic\);"
        r" topics are: .*/joint_states",
    ):
        open_log(path, load_robot(robot_file))
