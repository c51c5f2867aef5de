"""From an MCAP file or ROS 2 bag folder to a `Log`, mapped by the robot file's `mcap`
section: the wheel joints' angles and torques on the joint topic's time base (several
joints per side: positions averaged, efforts summed, as logs.convert does for columns),
VO poses, planar truth (x, y, yaw) and the IMU, each sorted by time with repeated stamps
dropped (with warnings)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from slipcli.data import Imu, Log, Truth, VoTrack
from slipcli.errors import LogFormatError
from slipcli.logs.convert import imu_track, log_from_arrays, row_wheel_speed_mps, signal_rates
from slipcli.logs.mcap_decode import Series, decode_float_arrays, decode_joint_states, decode_poses
from slipcli.logs.mcap_imu import check_imu_channel, decode_imu
from slipcli.logs.mcap_records import DEFAULT_OPTIONS, ReadOptions, scan
from slipcli.logs.mcap_types import Channel, Messages, Scan
from slipcli.robot import McapMapping, Robot


def _times(
    series_stamp: np.ndarray, series_log: np.ndarray, robot: Robot, origin_ns: int
) -> np.ndarray:
    """Seconds since `origin_ns`, differenced in integer nanoseconds (epoch stamps keep
    their precision), then divided by 1e9: correctly rounded, so a stamp of 15 000 000 000 ns
    is exactly the 15.0 a table's "15.0" parses to (times 1e-9 gives 15.000000000000002,
    one sample later on a 1 ms grid's VO update)."""
    ns = series_log if robot.mcap.time_source == "log" else series_stamp
    return (ns - origin_ns).astype(np.float64) / 1e9


def _sorted_unique(time_s: np.ndarray, what: str, source: str, warnings: list[str]) -> np.ndarray:
    """Indices that put messages in time order, dropping repeated stamps (with a warning)."""
    order = np.argsort(time_s, kind="stable")
    if np.any(np.diff(time_s) < 0):
        late = int(np.count_nonzero(np.diff(time_s) < 0))
        warnings.append(f"{source}: {late} {what} message(s) out of time order; sorted")
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = np.diff(time_s[order]) > 0
    if not keep.all():
        warnings.append(
            f"{source}: {int((~keep).sum())} {what} message(s) repeat an earlier stamp; dropped"
        )
    return order[keep]


def bag_topics(robot: Robot) -> set[str]:
    """The topics the robot file's `mcap` section reads."""
    mm = robot.mcap
    optional = (mm.torque_topic, mm.truth_topic, mm.imu_topic)
    return {mm.joint_topic, mm.vo_topic} | {t for t in optional if t}


def joint_names(robot: Robot) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The left and right driven wheels' joint names (one or several per side) of `robot.mcap`."""
    mm = robot.mcap
    return tuple(_listed(mm.left_joint)), tuple(_listed(mm.right_joint))


def _listed(names: str | tuple[str, ...]) -> list[str]:
    return [names] if isinstance(names, str) else list(names)


def read_bag(
    path: Path,
    robot: Robot,
    options: ReadOptions = DEFAULT_OPTIONS,
    scanned: Scan | None = None,
) -> Log:
    """Read the MCAP file or ROS 2 bag folder at `path` into a Log, mapped by `robot.mcap`;
    `options` as for reading; `scanned`: the bag's messages already gathered (ROS 1 /
    sqlite3 bags, see rosbags_reader).
    """
    mm = robot.mcap
    source = str(path)
    sc = scanned or scan(path, bag_topics(robot), options)
    warnings = list(sc.warnings)
    joint_ch = sc.by_topic(mm.joint_topic)
    if joint_ch is None:
        raise LogFormatError(
            f"{path}: topic '{mm.joint_topic}' not found (robot file: mcap.joint_topic);"
            f" topics are: {sc.topic_list()}"
        )
    left, right = joint_names(robot)
    joints = [*left, *right]
    js = decode_joint_states(joint_ch, sc.messages.get(joint_ch.id, Messages()), joints)
    warnings.extend(js.warnings)
    missing = [j for j in joints if j not in js.names_seen]
    if missing:
        raise LogFormatError(
            f"{path}: joint(s) {', '.join(repr(j) for j in missing)} not in {mm.joint_topic}"
            f" (robot file: mcap.left_joint/right_joint); joint names are:"
            f" {', '.join(js.names_seen) or 'none'}"
        )
    if js.empty_count:
        what = "all" if js.stamp_ns.size == 0 else str(js.empty_count)
        message = (
            f"{path}: {what} {mm.joint_topic} message(s) lack position values for the wheel"
            " joints (empty arrays, or not all of the named joints)"
        )
        if js.stamp_ns.size < 2:
            raise LogFormatError(message)
        warnings.append(message + "; skipped")
    chosen = js.log_ns if mm.time_source == "log" else js.stamp_ns
    origin = int(chosen.min())
    time_s = _times(js.stamp_ns, js.log_ns, robot, origin)
    keep = _sorted_unique(time_s, mm.joint_topic, source, warnings)
    time_s = time_s[keep]
    angles = ([js.position[j][keep] for j in left], [js.position[j][keep] for j in right])
    if mm.torque_topic:
        torque_ch = sc.by_topic(mm.torque_topic)
        if torque_ch is None:
            raise LogFormatError(
                f"{path}: topic '{mm.torque_topic}' not found (robot file: mcap.torque_topic);"
                f" topics are: {sc.topic_list()}"
            )
        tq = decode_float_arrays(torque_ch, sc.messages.get(torque_ch.id, Messages()))
        warnings.extend(tq.warnings)
        if tq.log_ns.size == 0:
            raise LogFormatError(f"{path}: no [left, right] values on {mm.torque_topic}")
        t_tq = (tq.log_ns - origin).astype(np.float64) / 1e9
        order = _sorted_unique(t_tq, mm.torque_topic, source, warnings)
        held = np.clip(np.searchsorted(t_tq[order], time_s + 1e-9, side="right") - 1, 0, None)
        torque = ([tq.values["left"][order][held]], [tq.values["right"][order][held]])
        torque_side = mm.torque_side
    else:
        torque = ([js.effort[j][keep] for j in left], [js.effort[j][keep] for j in right])
        no_effort = [j for j in joints if not np.isfinite(js.effort[j][keep]).any()]
        if no_effort:
            raise LogFormatError(
                f"{path}: {mm.joint_topic} has no effort for the wheel joint(s)"
                f" {', '.join(repr(j) for j in no_effort)}; give the torque command topic in"
                " the robot file (mcap.torque_topic)"
            )
        torque_side = mm.joint_side
    bad = ~np.logical_and.reduce([np.isfinite(c) for side in (*torque, *angles) for c in side])
    if bad.any():
        raise LogFormatError(
            f"{path}: {int(bad.sum())} {mm.joint_topic} sample(s) with NaN/inf position or"
            f" effort, first at t = {time_s[np.argmax(bad)]:.6f} s"
        )
    vo = _vo(sc, robot, source, warnings, origin)
    truth = _truth(sc, robot, source, warnings, origin)
    conv = dataclasses.replace(
        robot,
        log=dataclasses.replace(
            robot.log,
            torque_side=torque_side,
            encoder_side=mm.joint_side,
            encoder_input="angle_rad",
        ),
    )
    log = log_from_arrays(
        source, conv, time_s, torque, angles, vo, truth, tuple(warnings), start_ns=origin
    )
    log = dataclasses.replace(log, signals=_signals(robot, time_s, angles, torque))
    more: list[str] = []
    imu = _imu(sc, robot, log, more, origin)
    if imu is None and not more:
        return log
    return dataclasses.replace(log, imu=imu, warnings=log.warnings + tuple(more))


def _signals(
    robot: Robot,
    time_s: np.ndarray,
    angles: tuple[list[np.ndarray], list[np.ndarray]],
    torque: tuple[list[np.ndarray], list[np.ndarray]],
) -> dict[str, dict[str, float | bool]]:
    """Each wheel input's row rate and effective update rate (held values: a JointState
    publisher faster than its encoders repeats the last position; a torque topic slower than
    the joint states is held on their rows), as the table readers give them
    (convert.signal_rates): joints by name ("wheel_l position", "wheel_l effort"), the
    torque topic by element ("/cmd data[0]"). time_s: the joint messages' times [s]; angles,
    torque: the (left, right) lists of per-joint (or per-element) values on them."""
    mm = robot.mcap
    left, right = joint_names(robot)
    named = {}
    for joints, values in zip((left, right), angles, strict=True):
        named.update({f"{j} position": v for j, v in zip(joints, values, strict=True)})
    for k, (joints, values) in enumerate(zip((left, right), torque, strict=True)):
        if mm.torque_topic:
            named[f"{mm.torque_topic} data[{k}]"] = values[0]
        else:
            named.update({f"{j} effort": v for j, v in zip(joints, values, strict=True)})
    return signal_rates(time_s, named)


def _pose_series(sc: Scan, topic: str, robot: Robot, warnings: list[str]) -> Series | None:
    channel = sc.by_topic(topic)
    if channel is None:
        return None
    m = robot.log
    series = decode_poses(
        channel, sc.messages.get(channel.id, Messages()), (m.vo_x, m.vo_y, m.vo_yaw)
    )
    warnings.extend(series.warnings)
    return series


def _vo(sc: Scan, robot: Robot, source: str, warnings: list[str], origin: int) -> VoTrack | None:
    series = _pose_series(sc, robot.mcap.vo_topic, robot, warnings)
    if series is None or series.stamp_ns.size == 0:
        if robot.mcap.vo_topic != McapMapping().vo_topic:
            warnings.append(
                f"{source}: VO topic '{robot.mcap.vo_topic}' not found; topics are:"
                f" {sc.topic_list()}"
            )
        return None
    t = _times(series.stamp_ns, series.log_ns, robot, origin)
    keep = _sorted_unique(t, robot.mcap.vo_topic, source, warnings)
    v = series.values
    ok = keep[np.isfinite(v["x"][keep])]
    return VoTrack(t[ok], v["x"][ok], np.nan_to_num(v["y"][ok]), np.nan_to_num(v["yaw"][ok]))


def _optional_channel(
    sc: Scan, topic: str, default_topic: str, what: str, source: str
) -> Channel | None:
    """The channel of `topic` (the robot file's mcap.<what>_topic) in the log `source`; None
    when it is absent and is the default topic (an optional input), a LogFormatError naming
    the key and the log's topics when a topic the robot file chose is absent."""
    channel = sc.by_topic(topic)
    if channel is None and topic != default_topic:
        raise LogFormatError(
            f"{source}: topic '{topic}' not found (robot file: mcap.{what}_topic);"
            f" topics are: {sc.topic_list()}"
        )
    return channel


def _truth(sc: Scan, robot: Robot, source: str, warnings: list[str], origin: int) -> Truth | None:
    mm = robot.mcap
    if not mm.truth_topic:
        return None
    channel = _optional_channel(sc, mm.truth_topic, McapMapping().truth_topic, "truth", source)
    if channel is None:
        return None
    msgs = sc.messages.get(channel.id, Messages())
    if channel.schema_name.endswith("JointState"):
        if not mm.truth_joint or mm.truth_wheel_radius_m <= 0:
            raise LogFormatError(
                f"{source}: truth from JointState needs mcap.truth_joint and"
                " mcap.truth_wheel_radius_m in the robot file"
            )
        js = decode_joint_states(channel, msgs, [mm.truth_joint])
        warnings.extend(js.warnings)
        if mm.truth_joint not in js.names_seen:
            raise LogFormatError(
                f"{source}: joint '{mm.truth_joint}' not in {mm.truth_topic}; joint names are:"
                f" {', '.join(js.names_seen)}"
            )
        t = _times(js.stamp_ns, js.log_ns, robot, origin)
        keep = _sorted_unique(t, mm.truth_topic, source, warnings)
        x = np.unwrap(js.position[mm.truth_joint][keep]) * mm.truth_wheel_radius_m
        return Truth(time_s=t[keep], x_m=x - x[0], v_mps=np.gradient(x, t[keep]))
    series = _pose_series(sc, mm.truth_topic, robot, warnings)
    t = _times(series.stamp_ns, series.log_ns, robot, origin)
    keep = _sorted_unique(t, mm.truth_topic, source, warnings)
    v = series.values
    speed = v["v"][keep]
    yaw = v["yaw"][keep]
    return Truth(  # planar truth in its own frame, as a table's gt_x, gt_y, gt_yaw
        time_s=t[keep],
        x_m=v["x"][keep],
        v_mps=speed if np.isfinite(speed).all() else None,
        y_m=np.nan_to_num(v["y"][keep]),
        yaw_rad=np.unwrap(yaw) if np.isfinite(yaw).all() else yaw,  # a quaternion drops turns
    )


def _imu(sc: Scan, robot: Robot, log: Log, warnings: list[str], origin: int) -> Imu | None:
    """The IMU topic's forward acceleration and yaw rate, the accelerometer bias taken where
    the wheels stand (logs.convert.imu_track); None without the topic."""
    mm = robot.mcap
    if not mm.imu_topic:
        return None
    channel = _optional_channel(sc, mm.imu_topic, McapMapping().imu_topic, "imu", log.source)
    if channel is None:
        return None
    try:
        check_imu_channel(channel, "mcap.imu_topic")
    except LogFormatError as exc:
        raise LogFormatError(f"{log.source}: {exc}") from None
    try:
        series = decode_imu(channel, sc.messages.get(channel.id, Messages()))
    except LogFormatError as exc:
        raise LogFormatError(f"{exc} (robot file: mcap.imu_topic; empty: no IMU)") from None
    warnings.extend(series.warnings)
    if series.log_ns.size == 0:
        message = f"{log.source}: no messages on {mm.imu_topic} (robot file: mcap.imu_topic)"
        if mm.imu_topic != McapMapping().imu_topic:
            raise LogFormatError(message)
        warnings.append(message + "; no IMU used")  # the default topic is optional
        return None
    t = _times(series.stamp_ns, series.log_ns, robot, origin)
    keep = _sorted_unique(t, mm.imu_topic, log.source, warnings)
    t = t[keep]
    still = np.interp(t, log.time_s, row_wheel_speed_mps(log, robot))
    accel, gyro = series.accel_x_mps2[keep], series.gyro_z_rad_s[keep]
    imu = imu_track(t, accel, gyro, still, log.source, warnings)
    if imu is None:
        warnings.append(
            f"{log.source}: every {mm.imu_topic} message flags linear_acceleration and"
            " angular_velocity as absent (covariance[0] = -1); no IMU used"
        )
    return imu
