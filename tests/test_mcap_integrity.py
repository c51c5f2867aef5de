"""Damaged and hostile MCAP files and bags: CRCs, bounded decompression, decode errors with
their place, bag folders that point elsewhere. One test per bad input, asserting the message."""

from __future__ import annotations

import json
import struct
import time

import numpy as np
import pytest
import zstandard
from bagtools import joint_msg, msgdef, write_ros2_mcap
from click.testing import CliRunner
from conftest import simulated
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, DataEnd, Footer, Header
from mcap.writer import CompressionType, Writer

from slipcli.cli import cli
from slipcli.errors import LogFormatError
from slipcli.logs import open_log
from slipcli.logs.info import log_info
from slipcli.logs.mcap_records import MAGIC, ReadOptions
from slipcli.robot import Robot

SKIP = ReadOptions(skip_damaged=True)


@pytest.fixture(scope="module")
def cols():
    full = simulated(scenario="paper", seed=1)
    return {k: v[:3001] for k, v in full.items()}


def _flip_float(data: bytes, value: float) -> bytes:
    """`data` with the first float64 `value` changed to 5000.0."""
    packed = struct.pack("<d", value)
    assert packed in data
    return data.replace(packed, struct.pack("<d", 5000.0), 1)


@pytest.fixture
def flipped(tmp_path, cols):
    """An uncompressed bag with one JointState position changed after writing."""
    path = write_ros2_mcap(
        tmp_path / "run.mcap", cols, compression=CompressionType.NONE, chunk_size=64 * 1024
    )
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(_flip_float(path.read_bytes(), cols["enc_l"][2000] / 31.0))
    return bad


def test_flipped_float_in_uncompressed_chunk_is_an_error(flipped):
    with pytest.raises(LogFormatError, match=r"flipped.mcap: chunk at byte \d+: CRC mismatch"):
        open_log(flipped, Robot())


def test_skip_damaged_reads_past_the_chunk_and_counts_the_loss(flipped, cols):
    log = open_log(flipped, Robot(), SKIP)
    (warning,) = [w for w in log.warnings if "damaged" in w]
    lost = int(warning.split("about ")[1].split(" ")[0])
    assert "1 damaged record(s) skipped" in warning and "CRC mismatch" in warning
    vo_rows = int(np.isfinite(cols["vo_x"]).sum())
    # the lost chunk held JointState messages (and maybe a VO pose)
    assert cols["t"].size - log.time_s.size <= lost <= cols["t"].size - log.time_s.size + vo_rows
    assert 0 < lost < cols["t"].size / 2
    assert np.max(np.abs(log.angle_l_rad)) < 1e4  # the changed value (155000 rad) is not read
    gap = np.argmax(np.diff(log.time_s))  # the lost chunk's span holds the changed sample
    assert log.time_s[gap] < cols["t"][2000] < log.time_s[gap + 1]
    np.testing.assert_allclose(log.time_s[: gap + 1], cols["t"][: gap + 1], atol=1e-9)


def test_cli_flipped_float_exit_codes(flipped):
    runner = CliRunner()
    result = runner.invoke(cli, ["estimate", str(flipped), "--out", str(flipped.parent / "o")])
    assert result.exit_code == 1
    assert "CRC mismatch" in result.output and "--skip-damaged" in result.output
    args = ["estimate", str(flipped), "--out", str(flipped.parent / "o"), "--skip-damaged"]
    result = runner.invoke(cli, args)
    assert result.exit_code == 1 and "gap of 0.4" in result.output  # not bridged silently
    robot = flipped.parent / "robot.yaml"
    robot.write_text("estimator:\n  max_gap_s: 1.0\n")
    result = runner.invoke(cli, [*args, "--robot", str(robot)])
    assert result.exit_code == 0, result.output
    assert "damaged record(s) skipped" in result.output
    result = runner.invoke(cli, ["info", str(flipped), "--skip-damaged"])
    assert result.exit_code == 0, result.output


def test_info_on_corrupt_first_chunk_is_a_named_error(tmp_path, cols):
    path = write_ros2_mcap(
        tmp_path / "run.mcap", cols, compression=CompressionType.NONE, chunk_size=64 * 1024
    )
    data = bytearray(path.read_bytes())
    first_chunk = len(MAGIC) + 9 + int.from_bytes(data[9:17], "little")  # after the Header
    assert data[first_chunk] == 0x06
    data[first_chunk + 500] ^= 0xFF
    bad = tmp_path / "first.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match=r"first.mcap: chunk at byte \d+: CRC mismatch"):
        log_info(bad, Robot())


def test_info_skip_damaged_reads_the_summary_past_a_corrupt_first_chunk(tmp_path, cols):
    path = write_ros2_mcap(
        tmp_path / "run.mcap", cols, compression=CompressionType.NONE, chunk_size=64 * 1024
    )
    data = bytearray(path.read_bytes())
    data[len(MAGIC) + 9 + int.from_bytes(data[9:17], "little") + 500] ^= 0xFF
    (tmp_path / "first.mcap").write_bytes(bytes(data))
    info = log_info(tmp_path / "first.mcap", Robot(), SKIP)
    assert info["topics"]["/joint_states"]["count"] == cols["t"].size  # from the summary
    assert info["joint_names"] == [] and "CRC mismatch" in info["note"]


def test_a_bug_in_the_reader_is_not_a_damaged_chunk(tmp_path, cols, monkeypatch):
    """Only the named damage is skipped: an exception from slipcli's own code propagates."""
    import slipcli.logs.mcap_walk as walk  # imported where a chunk is walked (numba)

    path = write_ros2_mcap(tmp_path / "run.mcap", cols)

    def broken(buf):
        raise IndexError("a bug")

    monkeypatch.setattr(walk, "walk_records", broken)
    with pytest.raises(IndexError, match="a bug"):
        open_log(path, Robot(), SKIP)


def test_memory_budget_for_the_wanted_topics(tmp_path, cols, monkeypatch):
    import slipcli.logs.mcap_records as records

    path = write_ros2_mcap(tmp_path / "run.mcap", cols, chunk_size=16 * 1024)
    monkeypatch.setattr(records, "MEMORY_BUDGET_BYTES", 100_000)
    with pytest.raises(LogFormatError, match=r"run.mcap: the wanted topics hold more than"):
        open_log(path, Robot())


def _raw_mcap(path, chunk: Chunk, data_crc: int = 0):
    """An MCAP file with one hand-made chunk and no summary."""
    b = RecordBuilder()
    Header(profile="ros2", library="test").write(b)
    chunk.write(b)
    DataEnd(data_crc).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    path.write_bytes(MAGIC + b.end() + MAGIC)
    return path


def _zeros_chunk(size: int, declared: int) -> Chunk:
    return Chunk(
        compression="zstd",
        data=zstandard.ZstdCompressor().compress(bytes(size)),
        message_end_time=0,
        message_start_time=0,
        uncompressed_crc=0,
        uncompressed_size=declared,
    )


def test_zstd_bomb_fails_fast_in_estimate_and_info(tmp_path):
    path = _raw_mcap(tmp_path / "bomb.mcap", _zeros_chunk(200_000_000, 200_000_000))
    assert path.stat().st_size < 100_000
    runner = CliRunner()
    for args in (["estimate", str(path), "--out", str(tmp_path / "o")], ["info", str(path)]):
        start = time.perf_counter()
        result = runner.invoke(cli, args)
        assert time.perf_counter() - start < 2.0
        assert result.exit_code == 1
        assert "declares 200 MB of records, above slipcli's limit of 128 MiB per chunk" in (
            result.output
        )


def test_chunk_that_decompresses_past_its_declared_size(tmp_path):
    path = _raw_mcap(tmp_path / "liar.mcap", _zeros_chunk(50_000_000, 1000))
    with pytest.raises(LogFormatError, match=r"decompress to more than the 1000 bytes declared"):
        open_log(path, Robot())


def test_chunk_that_decompresses_short_of_its_declared_size(tmp_path):
    path = _raw_mcap(tmp_path / "short.mcap", _zeros_chunk(1000, 5000))
    with pytest.raises(
        LogFormatError, match=r"decompress to 1000 bytes, not the 5000 bytes declared"
    ):
        open_log(path, Robot())


def test_chunk_of_zero_records_is_damaged(tmp_path):
    path = _raw_mcap(tmp_path / "zeros.mcap", _zeros_chunk(9000, 9000))
    with pytest.raises(LogFormatError, match=r"invalid record \(op 0\) at byte 0 of its records"):
        open_log(path, Robot())


def test_lz4_garbage_chunk(tmp_path):
    chunk = Chunk("lz4", b"not lz4 at all", 0, 0, 0, 100)
    with pytest.raises(LogFormatError, match=r"chunk at byte 33: lz4 data does not decompress"):
        open_log(_raw_mcap(tmp_path / "lz4.mcap", chunk), Robot())


def test_data_section_crc_mismatch(tmp_path, cols):
    path = tmp_path / "crc.mcap"
    with open(path, "wb") as f:
        w = Writer(f, enable_data_crcs=True, compression=CompressionType.NONE)
        w.start()
        s = w.register_schema("x", "jsonschema", b"{}")
        c = w.register_channel("/joint_states", "json", s)
        w.add_message(c, 1, b"{}", 1)
        w.finish()
    data = bytearray(path.read_bytes())
    # the Header record's library name is covered only by the data section CRC
    at = data.index(b"python")
    data[at] = ord("P")
    path.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match=r"crc.mcap: data section CRC mismatch"):
        open_log(path, Robot())


def _bag_with_payloads(path, payloads, encoding="cdr", chunked=True, schema=None):
    """/joint_states messages with the given raw payloads (log time 1 ms apart); `schema`
    (name, text) replaces JointState's."""
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=chunked)
        w.start()
        if encoding == "cdr":
            name, text = schema or (
                "sensor_msgs/msg/JointState",
                msgdef("sensor_msgs/msg/JointState"),
            )
            s = w.register_schema(name, "ros2msg", text.encode())
        else:
            s = w.register_schema("foxglove.JointStates", "jsonschema", b"{}")
        c = w.register_channel("/joint_states", encoding, s)
        for k, data in enumerate(payloads):
            w.add_message(c, (k + 1) * 1_000_000, data, (k + 1) * 1_000_000)
        w.finish()
    return path


def _cdr_joint_payloads(cols, n):
    from mcap_ros2._dynamic import serialize_dynamic

    name = "sensor_msgs/msg/JointState"
    encode = serialize_dynamic(name, msgdef(name))[name]
    out = []
    for k in range(n):
        msg = joint_msg(cols["t"][k], cols, k)
        msg["header"]["stamp"] = {"sec": 0, "nanosec": (k + 1) * 1_000_000}
        out.append(encode(msg))
    return out


def test_one_bad_cdr_message_is_skipped_with_its_place(tmp_path, cols):
    payloads = _cdr_joint_payloads(cols, 200)
    payloads[57] = payloads[57][:30]  # cut inside the joint names
    path = _bag_with_payloads(tmp_path / "one_bad.mcap", payloads)
    log = open_log(path, Robot())
    assert log.time_s.size == 199
    (warning,) = [w for w in log.warnings if "skipped" in w]
    assert "1 of 200 messages on '/joint_states' skipped" in warning
    assert "one_bad.mcap: topic '/joint_states', message 57 (log time 0.058000 s)" in warning
    assert "does not decode as sensor_msgs/msg/JointState" in warning


def test_all_bad_cdr_messages_are_an_error(tmp_path, cols):
    payloads = [p[:30] for p in _cdr_joint_payloads(cols, 20)]
    path = _bag_with_payloads(tmp_path / "all_bad.mcap", payloads)
    with pytest.raises(
        LogFormatError,
        match=r"all_bad.mcap: topic '/joint_states', message 0 \(log time 0.001000 s\):"
        r" does not decode .* \(and all 19 others\)",
    ):
        open_log(path, Robot())


def _json_joints(cols, n):
    return [
        {
            "timestamp": {"sec": 0, "nsec": (k + 1) * 1_000_000},
            "joints": [
                {"name": "left_wheel_joint", "position": cols["enc_l"][k], "effort": 1.0},
                {"name": "right_wheel_joint", "position": cols["enc_r"][k], "effort": 1.0},
            ],
        }
        for k in range(n)
    ]


def test_malformed_json_joint_field_is_named(tmp_path, cols):
    objs = _json_joints(cols, 100)
    objs[10]["joints"][0]["position"] = "abc"
    objs[11]["joints"] = {"name": "x"}
    payloads = [json.dumps(o).encode() for o in objs]
    payloads[12] = b"{not json"
    log = open_log(_bag_with_payloads(tmp_path / "j.mcap", payloads, "json"), Robot())
    (warning,) = [w for w in log.warnings if "skipped" in w]
    assert "3 of 100 messages on '/joint_states' skipped" in warning
    assert "message 10 (log time 0.011000 s): a joint's position is str 'abc', not a number" in (
        warning
    )


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("joints", "x", r"'joints' is not a list of objects"),
        ("timestamp", {"sec": "soon"}, r"stamp sec is str 'soon', not a number"),
        ("timestamp", {"sec": 1e300}, r"stamp 1e\+300 s 0.0 ns is out of range"),
    ],
)
def test_all_malformed_json_is_an_error(tmp_path, cols, field, value, message):
    objs = _json_joints(cols, 5)
    for o in objs:
        o[field] = value
    payloads = [json.dumps(o).encode() for o in objs]
    with pytest.raises(LogFormatError, match=r"message 0 \(log time 0.001000 s\): " + message):
        open_log(_bag_with_payloads(tmp_path / "j.mcap", payloads, "json"), Robot())


def _bag_folder(tmp_path, cols, listed):
    folder = tmp_path / "bag"
    folder.mkdir()
    write_ros2_mcap(folder / "bag_0.mcap", cols)
    (folder / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  relative_file_paths:\n"
        + "".join(f"    - {name}\n" for name in listed)
    )
    return folder


def test_bag_listing_a_missing_file(tmp_path, cols):
    folder = _bag_folder(tmp_path, cols, ["bag_0.mcap", "bag_1.mcap"])
    with pytest.raises(LogFormatError, match=r"lists 'bag_1.mcap', which is missing"):
        open_log(folder, Robot())


@pytest.mark.parametrize("name", ["../outside.mcap", "/tmp/outside.mcap", "sub/../../o.mcap"])
def test_bag_listing_a_file_outside_the_folder_is_refused(tmp_path, cols, name):
    write_ros2_mcap(tmp_path / "outside.mcap", cols)
    folder = _bag_folder(tmp_path, cols, [name])
    with pytest.raises(LogFormatError, match=r"outside the bag folder; slipcli reads only"):
        open_log(folder, Robot())


def test_bag_metadata_with_yaml_aliases_is_refused(tmp_path, cols):
    folder = _bag_folder(tmp_path, cols, ["bag_0.mcap"])
    (folder / "metadata.yaml").write_text(
        "a: &a [x, x, x]\nb: &b [*a, *a, *a]\nrosbag2_bagfile_information: {}\n"
    )
    with pytest.raises(LogFormatError, match=r"metadata.yaml: YAML aliases \(\*name\) are not"):
        open_log(folder, Robot())


def test_interleaved_topics_read_correctly(tmp_path, cols):
    """Six topics in a fixed cycle and in a random order give the same JointState values."""
    from slipcli.logs.mcap_decode import decode_joint_states
    from slipcli.logs.mcap_records import scan

    payloads = _cdr_joint_payloads(cols, 500)
    rng = np.random.default_rng(3)
    for order in ("cycle", "random"):
        path = tmp_path / f"{order}.mcap"
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=16 * 1024)
            w.start()
            name = "sensor_msgs/msg/JointState"
            s = w.register_schema(name, "ros2msg", msgdef(name).encode())
            cj = w.register_channel("/joint_states", "cdr", s)
            others = [w.register_channel(f"/other{i}", "cdr", s) for i in range(5)]
            for k, data in enumerate(payloads):
                w.add_message(cj, k, data, k)
                extra = others if order == "cycle" else rng.choice(others, rng.integers(0, 6))
                for c in extra:
                    w.add_message(int(c), k, bytes(rng.integers(0, 256, rng.integers(1, 90))), k)
            w.finish()
        sc = scan(path, {"/joint_states"})
        ch = sc.by_topic("/joint_states")
        js = decode_joint_states(ch, sc.messages[ch.id], ["left_wheel_joint"])
        assert js.fast_count == 500
        np.testing.assert_array_equal(js.position["left_wheel_joint"], cols["enc_l"][:500] / 31.0)


def test_unchunked_file_reads_like_a_chunked_one(tmp_path, cols):
    payloads = _cdr_joint_payloads(cols, 300)
    chunked = open_log(_bag_with_payloads(tmp_path / "c.mcap", payloads), Robot())
    flat = open_log(_bag_with_payloads(tmp_path / "u.mcap", payloads, chunked=False), Robot())
    assert flat.time_s.size == 300
    for name in ("time_s", "angle_l_rad", "torque_r_nm"):
        np.testing.assert_array_equal(getattr(flat, name), getattr(chunked, name))


def _chunk_record(records: bytes, compression: str = "", records_len: int | None = None) -> bytes:
    """A Chunk record built by hand, so that its fields can disagree with its content."""
    name = compression.encode()
    content = (
        struct.pack("<QQQI", 0, 0, len(records), 0)
        + struct.pack("<I", len(name))
        + name
        + struct.pack("<Q", len(records) if records_len is None else records_len)
        + records
    )
    return b"\x06" + struct.pack("<Q", len(content)) + content


def _record(op: int, content: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(content)) + content


def _file_with(tmp_path, chunk: bytes):
    b = RecordBuilder()
    Header(profile="", library="test").write(b)
    head = MAGIC + b.end()
    DataEnd(0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    path = tmp_path / "hand.mcap"
    path.write_bytes(head + chunk + b.end() + MAGIC)
    return path


_MESSAGE = _record(0x05, struct.pack("<HIQQ", 1, 0, 5, 5) + b"payload")


@pytest.mark.parametrize(
    ("chunk", "message"),
    [
        (_chunk_record(_MESSAGE, records_len=10_000), r"its records run past the chunk's end"),
        (_chunk_record(_MESSAGE + b"\x05\xff\x00"), r"a record at byte 38 of its records runs"),
        (_chunk_record(_record(0x05, b"abc")), r"a Message record shorter than its header"),
        (
            _chunk_record(_record(0x03, struct.pack("<HI", 1, 99) + b"x")),
            r"corrupt Schema record \(a field of 99 bytes runs past the record's end\)",
        ),
        (_chunk_record(_MESSAGE, "brotli"), r"chunk compression 'brotli' is not supported"),
        (
            _chunk_record(b"\x00" * 20, "zstd"),
            r"zstd data does not decompress",
        ),
    ],
)
def test_hand_made_damaged_chunks(tmp_path, chunk, message):
    with pytest.raises(LogFormatError, match=r"hand.mcap: chunk at byte 29: " + message):
        open_log(_file_with(tmp_path, chunk), Robot())


def test_schema_that_does_not_parse(tmp_path, cols):
    payloads = _cdr_joint_payloads(cols, 3)
    payloads[1] = payloads[1][:-8]  # off the fast path: the schema is needed
    path = _bag_with_payloads(
        tmp_path / "s.mcap", payloads, schema=("sensor_msgs/msg/JointState", "float64[ x")
    )
    with pytest.raises(LogFormatError, match=r"cannot build a decoder for schema 'sensor_msgs"):
        open_log(path, Robot(), ReadOptions())


def test_wrong_message_type_on_the_joint_topic(tmp_path):
    from mcap_ros2._dynamic import serialize_dynamic

    name = "std_msgs/msg/Float64MultiArray"
    encode = serialize_dynamic(name, msgdef(name))[name]
    payloads = [encode({"data": [1.0, 2.0]}) for _ in range(4)]
    path = _bag_with_payloads(tmp_path / "w.mcap", payloads, schema=(name, msgdef(name)))
    with pytest.raises(
        LogFormatError, match=r"message 0 .* has no field 'header.stamp.sec' \(schema is not as"
    ):
        open_log(path, Robot())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("rosbag2_bagfile_information: [unclosed\n", r"metadata.yaml: not valid YAML"),
        (
            "rosbag2_bagfile_information:\n  relative_file_paths: bag_0.mcap\n",
            r"relative_file_paths must be a list of file names",
        ),
    ],
)
def test_bag_metadata_that_does_not_read(tmp_path, cols, text, message):
    folder = _bag_folder(tmp_path, cols, ["bag_0.mcap"])
    (folder / "metadata.yaml").write_text(text)
    with pytest.raises(LogFormatError, match=message):
        open_log(folder, Robot())


def test_info_with_a_damaged_summary_scans_the_file(tmp_path, cols):
    path = write_ros2_mcap(tmp_path / "run.mcap", cols)
    data = bytearray(path.read_bytes())
    summary_start = int.from_bytes(data[-8 - 20 : -8 - 12], "little")  # from the Footer
    data[summary_start + 40] ^= 0xFF
    (tmp_path / "bad_summary.mcap").write_bytes(bytes(data))
    info = log_info(tmp_path / "bad_summary.mcap", Robot())
    assert info["note"].startswith("summary section damaged (CRC mismatch")
    assert info["topics"]["/joint_states"]["count"] == cols["t"].size  # counted by the scan


def test_a_chunk_whose_opcode_was_damaged_is_not_skipped_silently(tmp_path, cols):
    """Found by the fuzz: a chunk's opcode byte changed to 0x64 (not an MCAP record) made the
    reader skip the whole chunk as an unknown record, and the gap (54 ms) was bridged."""
    path = write_ros2_mcap(tmp_path / "run.mcap", cols, chunk_size=16 * 1024)
    data = bytearray(path.read_bytes())
    at = len(MAGIC)
    chunks = []
    while True:  # the top-level records of the data section
        op, length = data[at], int.from_bytes(data[at + 1 : at + 9], "little")
        if op == 0x06:
            chunks.append(at)
        if op in (0x0F, 0x02):
            break
        at += 9 + length
    assert len(chunks) >= 3
    data[chunks[1]] = 0x64
    bad = tmp_path / "bad_op.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(
        LogFormatError, match=rf"bad_op.mcap: record at byte {chunks[1]} .* has opcode 0x64"
    ):
        open_log(bad, Robot())
    log = open_log(bad, Robot(), SKIP)
    (warning,) = [w for w in log.warnings if "damaged" in w]
    assert "plus what 1 unreadable record(s) held" in warning
    assert log.time_s.size < cols["t"].size  # the hidden chunk's messages are missing
