"""Results for other tools: an MCAP that opens in Foxglove beside the robot's own data, and
TUM trajectories (`t x y z qx qy qz qw`) for evo and other evaluation tools.

The MCAP pose is the planar pose (x, y, yaw about z; estimation.planar) in the frame
`slipcli`: the VO poses' frame for VO-fused methods, else the start pose's.

TUM (`--tum`, `--tum-all`): the files hold exactly what the report scores, so `evo_ape tum
truth.tum NAME.tum` gives the report's position rmse. A run with a planar truth or with
turns: 2-D poses (the `planar` block's tracks and frame), the along-path tracks in along/;
otherwise the distance along the path on the x axis (the `position` block). B's estimate
jumps at each VO reset (a correction, not motion); its TUM track is
evaluation.tracks.continuous (the pre-update pose at each reset, the correction taken in
over the next interval), and report.json `tum` gives that track's rmse beside B's own.
The tracks themselves come from evaluation.tracks.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from slipcli.errors import LogFormatError, OutputError
from slipcli.estimation.run import Estimate
from slipcli.report.files import check_target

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
PATH_SCHEMA = {
    "title": "foxglove.PosesInFrame",
    "type": "object",
    "properties": {
        "timestamp": POSE_SCHEMA["properties"]["timestamp"],
        "frame_id": {"type": "string"},
        "poses": {"type": "array", "items": {"type": "object"}},
    },
}
PATH_POSES = 2000  # /slipcli/path holds at most this many poses of the whole run
STATE_FIELDS = ("x", "v", "slip_l", "slip_r", "fdr", "x_wo", "v_wo")
DEFAULT_MCAP_RATE_HZ = 50.0


def _stride(est: Estimate, rate_hz: float) -> int:
    dt = float(est.time_s[1] - est.time_s[0]) if est.time_s.size > 1 else 1.0
    return max(1, int(round(1.0 / (rate_hz * dt))))


def copy_topics(writer: Any, sources: list[Path]) -> int:
    """Every message of the MCAP files `sources` (schemas, channels, times kept) into the
    open `writer`; returns the number copied. A file mcap cannot read: LogFormatError."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    copied = 0
    for source in sources:
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        try:
            with open(source, "rb") as f:
                for schema, channel, message in make_reader(f).iter_messages():
                    if schema is not None and schema.id not in schemas:
                        schemas[schema.id] = writer.register_schema(
                            schema.name, schema.encoding, schema.data
                        )
                    if channel.id not in channels:
                        channels[channel.id] = writer.register_channel(
                            channel.topic,
                            channel.message_encoding,
                            schemas.get(channel.schema_id, 0),
                            channel.metadata,
                        )
                    writer.add_message(
                        channels[channel.id],
                        message.log_time,
                        message.data,
                        message.publish_time,
                        message.sequence,
                    )
                    copied += 1
        except (McapError, ValueError, EOFError, struct.error) as exc:
            raise LogFormatError(
                f"{source}: cannot copy its topics into --mcap-out ({exc}); a damaged file"
                " cannot be copied, leave out --mcap-out-with-input"
            ) from None
    return copied


def write_mcap(
    est: Estimate,
    path: Path,
    start_ns: int = 0,
    rate_hz: float = DEFAULT_MCAP_RATE_HZ,
    copy_from: list[Path] = (),
) -> int:
    """Pose (foxglove.PoseInFrame) and state time series (JSON) of the estimate `est` at the
    input's time stamps (the log's first stamp `start_ns` plus its time), every n-th sample
    for `rate_hz`, into `path`; returns the number of samples written. /slipcli/path
    (foxglove.PosesInFrame) is the whole estimated path, at most PATH_POSES poses, in one
    message at the first time stamp, so a 3-D panel shows it during all of the playback.
    `copy_from`: MCAP files (the input's) whose topics are copied in first, beside /slipcli/*.
    """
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
        copy_topics(writer, list(copy_from))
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
        path_schema = writer.register_schema(
            "foxglove.PosesInFrame", "jsonschema", json.dumps(PATH_SCHEMA).encode()
        )
        path_ch = writer.register_channel("/slipcli/path", "json", path_schema)

        def pose_at(i: int) -> dict:
            return {
                "position": {"x": px[i], "y": py[i], "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": qz[i], "w": qw[i]},
            }

        def stamp_of(t_ns: int) -> dict:
            return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}

        first_ns = int(ns[0])
        along = np.unique(np.linspace(0, rows.size - 1, min(rows.size, PATH_POSES)).round())
        path = {
            "timestamp": stamp_of(first_ns),
            "frame_id": "slipcli",
            "poses": [pose_at(int(i)) for i in along],
        }
        writer.add_message(path_ch, first_ns, json.dumps(path).encode(), first_ns)
        for i, t_ns in enumerate(ns.tolist()):
            pose = {"timestamp": stamp_of(t_ns), "frame_id": "slipcli", "pose": pose_at(i)}
            writer.add_message(pose_ch, t_ns, json.dumps(pose).encode(), t_ns)
            state = {k: values[k][i] for k in STATE_FIELDS}
            writer.add_message(state_ch, t_ns, json.dumps(state).encode(), t_ns)
        writer.finish()
    return int(rows.size)


def write_tum_track(
    path: Path, time_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, yaw_rad: np.ndarray,
    start_ns: int = 0,
) -> None:  # fmt: skip
    """`t x y z qx qy qz qw` per sample (space separated, no header), yaw about z; `t` is
    the log's own time (its first stamp `start_ns` plus `time_s`), rounded to 1 us,
    positions to 1 um. path: the file; x_m, y_m, yaw_rad: the pose per sample.
    """
    zeros = np.zeros(time_s.size)
    half = 0.5 * yaw_rad
    table = pa.table(
        {
            "t": np.round(time_s + start_ns * 1e-9, 6),
            "x": np.round(x_m, 6) + 0.0,
            "y": np.round(y_m, 6) + 0.0,
            "z": zeros,
            "qx": zeros,
            "qy": zeros,
            "qz": np.round(np.sin(half), 9) + 0.0,
            "qw": np.round(np.cos(half), 9),
        }
    )
    options = pacsv.WriteOptions(include_header=False, delimiter=" ", quoting_style="none")
    pacsv.write_csv(table, path, write_options=options)


Track = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # time_s, x_m, y_m, yaw_rad


def write_tum_all(
    folder: Path, planar: dict[str, Track] | None, along: dict[str, Track], start_ns: int = 0
) -> None:
    """`--tum-all`: NAME.tum per track into `folder`; the 2-D poses at the top with the
    along-path tracks in along/ when `planar` is given, else the along-path tracks at the
    top. `start_ns`: the log's first stamp.
    """
    top = planar if planar is not None else along
    for name, track in top.items():
        write_tum_track(folder / f"{name}.tum", *track, start_ns)
    if planar is not None:
        (folder / "along").mkdir()
        for name, track in along.items():
            write_tum_track(folder / "along" / f"{name}.tum", *track, start_ns)


def check_tum_all(
    out: Path, folder: Path, extras: list[Path], force: bool, inputs: list[Path]
) -> None:
    """--tum-all's `folder`: refused as an output folder is (`force`, `inputs` as for
    check_target), and apart from the other outputs (`out`, the output folder, and
    `extras`, the other output files).
    """
    check_target(folder, force, inputs, folder=True)
    real = folder.resolve()
    for other in [out, *extras]:
        if real == other.resolve() or real.is_relative_to(other.resolve()):
            raise OutputError(f"{folder}: --tum-all must not be or lie inside {other}")
        if other.resolve().is_relative_to(real):
            raise OutputError(f"{folder}: --tum-all must not hold the output {other}")
