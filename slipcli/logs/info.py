"""`slipcli info`: what a log holds and which part of it feeds each slipcli input.

For MCAP the summary section answers at once (no chunk is read but the first one of the
joint topic, to list its joint names; `logs.mcap_info`); a file without a summary is
scanned. The MCAP and rosbags readers are imported only for such logs: `info` on a table
does not load them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from slipcli.choices import TABLE_SUFFIXES, is_parquet
from slipcli.errors import LogFormatError, MissingInputError
from slipcli.logs.convert import (
    _TIME_SCALE,
    optional_columns,
    relative_time,
    required_columns,
    signal_columns,
    signal_rates,
)
from slipcli.logs.options import DEFAULT_OPTIONS, ReadOptions
from slipcli.logs.table import column_values, csv_source
from slipcli.robot import Robot


def rosbag_info(path: Path, robot: Robot) -> dict[str, Any]:
    """`bag_info` for ROS 1 bags and ROS 2 sqlite3 bags at `path` (counts from the bag's
    index), mapped by `robot.mcap`.
    """
    from slipcli.logs.mcap_info import bag_inputs
    from slipcli.logs.rosbags_reader import kind_of, rosbag_summary

    s = rosbag_summary(path, robot.mcap.joint_topic)
    topics = s["topics"]
    duration = max(0.0, (s["end_ns"] - s["start_ns"]) * 1e-9)
    for t in topics.values():
        t["rate_hz"] = t["count"] / duration if duration > 0 else 0.0
    return {
        "log": str(path),
        "kind": kind_of(path),
        "files": [str(f) for f in s["files"]],
        "start_s": s["start_ns"] * 1e-9,
        "end_s": s["end_ns"] * 1e-9,
        "duration_s": duration,
        "topics": topics,
        "joint_names": list(s["names"]),
        "inputs": bag_inputs(topics, s["names"], robot),
        "time_source": f"{robot.mcap.time_source} (robot file mcap.time_source)",
        "note": None,
    }


def table_info(path: Path, robot: Robot) -> dict[str, Any]:
    """Columns, rows, time span (in the unit `log.time_unit` names) and each input's column
    with its effective update rate (held values, see convert.update_rows), of the table at
    `path` mapped by `robot.log`.
    """
    import pyarrow.csv as pacsv

    m = robot.log
    if is_parquet(path.name):
        import pyarrow.parquet as pq  # only here: a CSV's `info` does without it (20-30 ms)

        with pq.ParquetFile(path) as file:  # not pq.read_table: that imports pandas
            columns = file.metadata.schema.names
            wanted = [c for c in required_columns(robot) if c in columns]
            table = file.read(columns=wanted)
    else:
        with csv_source(path) as source, pacsv.open_csv(source) as reader:
            columns = reader.schema.names
        wanted = [c for c in required_columns(robot) if c in columns]
        options = pacsv.ConvertOptions(include_columns=wanted)
        with csv_source(path) as source:
            table = pacsv.read_csv(source, convert_options=options)
    rows = table.num_rows if wanted else None
    info: dict[str, Any] = {"log": str(path), "kind": "table", "columns": columns, "rows": rows}
    time_s = None
    if m.time in wanted and table.num_rows > 1:
        kind = table.column(m.time).type
        if not (pa.types.is_integer(kind) or pa.types.is_floating(kind)):
            raise LogFormatError(f"{path}: column '{m.time}': not numbers ({kind})")
        column = table.column(m.time)
        integer = pa.types.is_integer(kind) and column.null_count == 0
        raw = column_values(column, np.int64 if integer else np.float64)
        time_s, start_ns = relative_time(raw, m.time_unit)
        if np.all(np.isfinite(time_s)):
            info.update(
                start_s=start_ns * 1e-9,
                end_s=start_ns * 1e-9 + float(time_s[-1]),
                duration_s=float(time_s[-1]),
                rate_hz=float(1 / np.median(np.diff(time_s))) if time_s[-1] > 0 else 0.0,
            )
            if time_s[-1] > 0:
                info["note"] = time_unit_note(float(np.median(np.diff(time_s))), m.time_unit)
        else:
            time_s = None
    inputs: dict[str, dict[str, Any]] = {
        "time": {"source": m.time, "status": "ok" if m.time in columns else "MISSING"}
    }
    for key, names in signal_columns(robot).items():
        status = "ok" if all(c in columns for c in names) else "MISSING"
        inputs[key] = {"source": " + ".join(names), "status": status}
    if m.torque_input == "power":
        inputs["voltage"] = {
            "source": m.voltage,
            "status": "ok" if m.voltage in columns else "MISSING",
        }
    for key, col in zip(
        ("vo_x", "vo_y", "vo_yaw", "truth_x", "truth_v"), optional_columns(robot), strict=False
    ):
        inputs[key] = {"source": col, "status": "ok" if col in columns else "absent (optional)"}
    for key, col in (("imu_accel_x", m.imu_accel_x), ("imu_gyro_z", m.imu_gyro_z)):
        inputs[key] = {"source": col, "status": "ok" if col in columns else "absent (optional)"}
    info["inputs"] = inputs
    if time_s is not None and time_s[-1] > 0:
        named = {}
        for c in wanted[1:] if wanted[0] == m.time else wanted:
            data = table.column(c)
            if pa.types.is_floating(data.type) or pa.types.is_integer(data.type):
                named[c] = column_values(data)
        info["signals"] = signal_rates(time_s, named)
    info["units"] = (
        f"torque: {m.torque_input}, {m.torque_side} side; encoder: {m.encoder_input},"
        f" {'wheel surface' if m.encoder_input == 'velocity_mps' else m.encoder_side + ' side'};"
        f" drive: {m.drive}; time in {m.time_unit}"
    )
    return info


# `info` reads a bag's index, not its messages; decoding them for the update rates (held
# values) costs about 7 us per message (4 s for a 10-minute 1 kHz bag), so larger bags leave
# the rates to the estimate's report.
INFO_DECODE_MAX_MESSAGES = 200_000


def _with_signals(
    info: dict[str, Any], path: Path, robot: Robot, options: ReadOptions
) -> dict[str, Any]:
    """A bag's `info` with each wheel input's effective update rate (`signals`, as for a
    table: held values, convert.update_rows), from reading the log at `path` with `robot`
    and `options`; where it cannot be read as mapped, `info` unchanged but a note saying why
    (the inputs above show what is missing)."""
    from slipcli.errors import SlipError
    from slipcli.logs import open_log

    if any(
        feed["status"] != "ok" for key, feed in info["inputs"].items() if key[:3] in ("enc", "tor")
    ):
        return info
    messages = sum(int(topic.get("count", 0)) for topic in info.get("topics", {}).values())
    if messages > INFO_DECODE_MAX_MESSAGES:
        why = (
            f"update rates not decoded ({messages} messages; info decodes up to"
            f" {INFO_DECODE_MAX_MESSAGES}): estimate's report.md lists them"
        )
        info["note"] = f"{info['note']}; {why}" if info.get("note") else why
        return info
    try:
        info["signals"] = open_log(path, robot, options).signals
    except SlipError as exc:
        why = f"update rates unknown: {str(exc).splitlines()[0]}"
        info["note"] = f"{info['note']}; {why}" if info.get("note") else why
    return info


def log_info(path: Path, robot: Robot, options: ReadOptions = DEFAULT_OPTIONS) -> dict[str, Any]:
    """A description of the log at `path` and of how the robot file (`robot`) maps it onto
    slipcli's inputs; `options` as for reading.
    """
    path = Path(path)
    if not path.exists():
        raise MissingInputError(f"{path}: no such file")  # exit 2, as estimate's
    if path.is_dir() or not path.name.lower().endswith(TABLE_SUFFIXES):
        return _bag_or_refusal(path, robot, options)
    try:
        return with_dates(table_info(path, robot))
    except LogFormatError:
        raise
    except (OSError, ValueError) as exc:
        raise LogFormatError(f"{path}: cannot read: {str(exc).splitlines()[0]}") from None


def _bag_or_refusal(path: Path, robot: Robot, options: ReadOptions) -> dict[str, Any]:
    """`log_info` of what is not a table: a bag (its readers imported here, 10-20 ms a
    table's `info` does without), else the refusal naming what slipcli reads."""
    from slipcli.logs import SUPPORTED, is_bag_dir
    from slipcli.logs.rosbags_reader import is_rosbags_input

    if (path.is_file() or is_bag_dir(path)) and is_rosbags_input(path):
        return with_dates(_with_signals(rosbag_info(path, robot), path, robot, options))
    if is_bag_dir(path) or path.name.lower().endswith(".mcap"):
        from slipcli.logs.mcap_info import bag_info

        return with_dates(_with_signals(bag_info(path, robot, options), path, robot, options))
    raise LogFormatError(f"{path}: not a log file or ROS 2 bag ({', '.join(SUPPORTED)})")


# A wheel logger's median step lies within these (10 kHz .. 2 Hz); outside, the time column
# is likely in another unit than log.time_unit says.
_PLAUSIBLE_STEP_S = (1e-4, 0.5)


def time_unit_note(median_step_s: float, declared: str) -> str | None:
    """A hint to set log.time_unit when the median step median_step_s is implausible in the
    `declared` unit and plausible in another (the hint `estimate` gives when it refuses such
    a log).
    """
    low, high = _PLAUSIBLE_STEP_S
    if low <= median_step_s <= high:
        return None
    for unit, scale in _TIME_SCALE.items():
        step_s = median_step_s * scale / _TIME_SCALE[declared]
        if unit != declared and low <= step_s <= high:
            return (
                f"the time column looks like {unit} (median step {step_s * 1e3:.3g} ms):"
                f" set log.time_unit: {unit} in the robot file (now {declared})"
            )
    return None


EPOCH_FROM_S = 1e8  # stamps from 1973 on are dates (epoch seconds); smaller: time since start


def iso_utc(seconds: float) -> str | None:
    """Epoch seconds [s] as an ISO 8601 UTC date to the microsecond; None for a relative time."""
    import datetime

    if not np.isfinite(seconds) or seconds < EPOCH_FROM_S:
        return None
    try:
        stamp = datetime.datetime.fromtimestamp(round(seconds, 6), datetime.timezone.utc)
    except (OverflowError, OSError, ValueError):  # past year 9999: not a date in seconds
        return None
    return stamp.isoformat(timespec="microseconds").replace("+00:00", "Z")


def with_dates(info: dict[str, Any]) -> dict[str, Any]:
    """`info` with `start_utc` and `end_utc` beside `start_s` and `end_s` (None for relative
    times).
    """
    if "start_s" in info:
        info["start_utc"], info["end_utc"] = iso_utc(info["start_s"]), iso_utc(info["end_s"])
    return info


def format_info(info: dict[str, Any]) -> str:
    """`slipcli info`'s text for `info` (`log_info`): span, inputs with their sources and
    rates, topics or columns.
    """
    lines = [f"{info['log']} ({info['kind']})"]
    if "duration_s" in info:
        if info.get("start_utc"):
            span = f"start {info['start_utc']}, end {info['end_utc']}"
        else:  # a relative time column: seconds since the log's own zero
            span = f"start {info['start_s']:.6f} s, end {info['end_s']:.6f} s; not dates"
        lines.append(f"  duration {info['duration_s']:.3f} s  ({span})")
    if info.get("note"):
        lines.append(f"  note: {info['note']}")
    if "topics" in info:
        lines.append(f"  {'topic':<32} {'type':<36} {'encoding':<8} {'count':>9} {'rate Hz':>9}")
        for name, t in sorted(info["topics"].items()):
            lines.append(
                f"  {name:<32} {t['type']:<36} {t['encoding']:<8} {t['count']:>9}"
                f" {t['rate_hz']:>9.1f}"
            )
        if info.get("joint_names"):
            lines.append(f"  joints: {', '.join(info['joint_names'])}")
    else:
        lines.append(f"  {info['rows']} rows; columns: {', '.join(info['columns'])}")
        if "rate_hz" in info:
            lines.append(f"  sample rate {info['rate_hz']:.4g} Hz (median)")
    row = "message" if "topics" in info else "row"
    for name, r in info.get("signals", {}).items():
        held = "held between updates" if r["held"] else f"updated every {row}"
        lines.append(
            f"  {name:<14} updated at {r['update_hz']:.4g} Hz ({held}); value changes"
            f" {r['changes_hz']:.3g} times/s"
        )
    if "units" in info:
        lines.append(f"  units: {info['units']}")
    lines.append("  slipcli inputs:")
    for name, feed in info["inputs"].items():
        lines.append(f"    {name:<14} <- {feed['source'] or '-'}  [{feed['status']}]")
    return "\n".join(lines)
