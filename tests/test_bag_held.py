"""Held values in MCAP (#14): a JointState publisher faster than its encoders repeats the last
position, a torque topic slower than the joint states is held on their rows; both are found
and their real update rates shown, as for a table (logs.convert.update_rows)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from bagtools import write_ros2_mcap

from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.convert import log_from_columns
from slipcli.logs.info import format_info, log_info
from slipcli.robot import Robot


def _held_cols(rows_hz: float = 20.0, update_hz: float = 1.0, seconds: float = 10.0) -> dict:
    """A wheel turning at 2 rad/s (motor side), torque 0.1 N m + a 1 Hz sine, both updated at
    `update_hz` and carried on every row of a `rows_hz` log."""
    t = np.arange(0, seconds, 1 / rows_hz)
    fresh = np.floor(t * update_hz + 1e-9) / update_hz  # time of the last update
    torque = 0.1 + 0.05 * np.sin(2 * np.pi * fresh)
    nan = np.full(t.size, np.nan)
    return {"t": t, "torque_l": torque, "torque_r": torque, "enc_l": 2.0 * fresh,
            "enc_r": 2.0 * fresh, "vo_x": nan, "vo_y": nan, "vo_yaw": nan}  # fmt: skip


def test_mcap_held_joint_values_are_found_and_their_rate_reported(tmp_path):
    cols = _held_cols()
    log = open_log(write_ros2_mcap(tmp_path / "held.mcap", cols), Robot())
    left = log.signals["left_wheel_joint position"]
    assert left["held"] and left["update_hz"] == pytest.approx(1.0)
    assert left["rows_hz"] == pytest.approx(20.0)
    assert log.signals["right_wheel_joint effort"]["held"]
    notes = align(log, Robot()).warnings  # said on screen and in the report, as for a table
    assert any("'left_wheel_joint position' holds its value" in w for w in notes)
    # the angles between the real updates, as the table reader makes them
    table = log_from_columns("held", Robot(), {k: cols[k] for k in cols if k[:2] != "vo"})
    np.testing.assert_allclose(log.angle_l_rad, table.angle_l_rad, atol=1e-9)
    inside = cols["t"] <= 9.0  # after the last update the log cannot tell
    np.testing.assert_allclose(log.angle_l_rad[inside], 2.0 * cols["t"][inside], atol=1e-9)


def test_mcap_joint_values_updated_every_message_are_not_held(tmp_path):
    cols = _held_cols(update_hz=20.0)
    log = open_log(write_ros2_mcap(tmp_path / "fresh.mcap", cols), Robot())
    assert not log.signals["left_wheel_joint position"]["held"]
    assert log.signals["left_wheel_joint position"]["update_hz"] == pytest.approx(20.0)


def test_mcap_torque_topic_slower_than_the_joints_is_held(tmp_path):
    cols = _held_cols(update_hz=20.0)
    fresh = np.floor(cols["t"] * 2.0 + 1e-9) / 2.0  # torque updated at 2 Hz, encoders at 20 Hz
    cols["torque_l"] = cols["torque_r"] = 0.1 + 0.05 * np.sin(2 * np.pi * fresh)
    path = write_ros2_mcap(tmp_path / "cmd.mcap", cols, torque_topic=True)
    mapping = dataclasses.replace(Robot().mcap, torque_topic="/wheel_torque_cmd")
    robot = dataclasses.replace(Robot(), mcap=mapping)
    signals = open_log(path, robot).signals
    assert signals["/wheel_torque_cmd data[0]"]["held"]
    assert signals["/wheel_torque_cmd data[0]"]["update_hz"] == pytest.approx(2.0)
    assert not signals["left_wheel_joint position"]["held"]


def test_info_shows_the_update_rate_of_mcap_signals(tmp_path):
    path = write_ros2_mcap(tmp_path / "held.mcap", _held_cols())
    info = log_info(path, Robot())
    assert info["signals"]["left_wheel_joint position"]["update_hz"] == pytest.approx(1.0)
    text = format_info(info)
    assert "left_wheel_joint position updated at 1 Hz (held between updates)" in text


def test_info_on_an_unreadable_mapping_says_why_rates_are_unknown(tmp_path):
    cols = _held_cols()
    cols["enc_l"] = cols["enc_l"].copy()
    cols["enc_l"][5] = np.nan  # a NaN position: the reader refuses the log
    info = log_info(write_ros2_mcap(tmp_path / "nan.mcap", cols), Robot())
    assert "signals" not in info
    assert "update rates unknown:" in info["note"] and "NaN/inf position" in info["note"]


def test_info_leaves_a_large_bags_update_rates_to_the_report(tmp_path, monkeypatch):
    """info reads a bag's index, not its messages: above INFO_DECODE_MAX_MESSAGES it does not
    decode them for the rates and says where they are (a 10-minute 1 kHz bag took 4 s CPU)."""
    import slipcli.logs.info as info_module

    path = write_ros2_mcap(tmp_path / "held.mcap", _held_cols())
    messages = sum(t["count"] for t in log_info(path, Robot())["topics"].values())
    monkeypatch.setattr(info_module, "INFO_DECODE_MAX_MESSAGES", messages - 1)
    info = log_info(path, Robot())
    assert "signals" not in info
    assert f"update rates not decoded ({messages} messages;" in info["note"]
    assert "report.md lists them" in format_info(info)
