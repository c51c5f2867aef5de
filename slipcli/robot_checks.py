"""Checks of robot-file values: one key against its schema entry (`_coerce`), and the keys
against each other (`_check_consistency`, e.g. gamma_1 + gamma_2 = 1, no column mapped twice).

A problem between keys is reported at the first of them the file sets (`file:line: key:`),
so that it names a line as a one-key problem does, even when the other key is a default.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from slipcli.errors import ConfigError
from slipcli.robot_schema import _Key

if TYPE_CHECKING:  # robot.py imports this module; the types only annotate
    from slipcli.robot import LogMapping, Robot

_ANY_NUMBER = 1e12  # a number key without its own range: beyond this it is not physics
# log keys naming a column: two of them naming the same column is a mistake.
_COLUMN_KEYS = (
    *("time", "torque_left", "torque_right", "encoder_left", "encoder_right"),
    *("vo_x", "vo_y", "vo_yaw", "truth_x", "truth_v"),
)
_REQUIRED_COLUMN_KEYS = _COLUMN_KEYS[:5]


def _column_keys(log: LogMapping) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(required, optional) log keys naming columns, for the drive layout and torque input."""
    required: tuple[str, ...] = _REQUIRED_COLUMN_KEYS
    if log.drive == "single":
        required = ("time", "motor_torque", "motor_encoder")
    if log.torque_input == "power":
        required += ("voltage",)
    return required, (*_COLUMN_KEYS[5:], "imu_accel_x", "imu_gyro_z")


def _column_names(value: str | tuple[str, ...]) -> tuple[str, ...]:
    return (value,) if isinstance(value, str) else tuple(value)


def _coerce(value: Any, default: Any, key: _Key, where: str) -> Any:
    if key.check.startswith("auto_"):
        if value == "auto":
            return value
        if isinstance(value, str):
            raise ConfigError(f"{where}: expected a number or 'auto', got {value!r}")
        key, default = dataclasses.replace(key, check=key.check[5:]), 0.0
    if key.check == "columns":
        names = [value] if isinstance(value, str) else value
        if not isinstance(names, list) or not names or not all(isinstance(c, str) for c in names):
            raise ConfigError(f"{where}: expected a column name or a list of them, got {value!r}")
        return value if isinstance(value, str) else tuple(names)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected text, got {type(value).__name__} {value!r}")
        if key.choices and value not in key.choices:
            raise ConfigError(f"{where}: '{value}' is not one of: {', '.join(key.choices)}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(f"{where}: expected a finite number, got {value}")
    if key.check == "pos" and value <= 0:
        raise ConfigError(f"{where}: must be > 0, got {value:g}")
    if key.check == "nonneg" and value < 0:
        raise ConfigError(f"{where}: must be >= 0, got {value:g}")
    if key.check == "unit" and not 0 < value < 1:
        raise ConfigError(f"{where}: must be between 0 and 1 (exclusive), got {value:g}")
    low = key.low if key.low is not None else (None if key.high is not None else -_ANY_NUMBER)
    high = key.high if key.high is not None else (None if key.low is not None else _ANY_NUMBER)
    if (low is not None and value < low) or (high is not None and value > high):
        span = key.range_text() or f"-{_ANY_NUMBER:g} .. {_ANY_NUMBER:g}"
        raise ConfigError(f"{where}: {value:g} is outside the physical range {span}")
    return value


def _check_consistency(
    robot: Robot,
    where: Callable[..., str],
    lines: Mapping[tuple[str, ...], int],
) -> list[str]:
    """Problems between keys (each key alone is already in range), each at the line of the
    first key involved that the file sets.

    where(section, key): `file:line: section.key` (robot.robot_from_mapping); lines: the
    line of each (section, key) the file sets.
    """

    def at(section: str, *keys: str) -> str:
        """The first of `keys` (in `section`) that the file sets; the first when it sets none."""
        return next((k for k in keys if (section, k) in lines), keys[0])

    def where_of(section: str, *keys: str) -> str:
        return where(section, at(section, *keys))

    out = []
    est, log, mcap = robot.estimator, robot.log, robot.mcap
    if abs(est.gamma_1 + est.gamma_2 - 1.0) > 1e-9:
        out.append(
            f"{where_of('estimator', 'gamma_2', 'gamma_1')}: gamma_1 + gamma_2 must be 1"
            f" (eq. (18), (19)), got {est.gamma_1:g} + {est.gamma_2:g}"
            f" = {est.gamma_1 + est.gamma_2:g}"
        )
    numbers = all(isinstance(v, float) for v in (est.sample_time_s, est.filter_tau_s))
    if numbers and est.sample_time_s > est.filter_tau_s / 2:
        out.append(
            f"{where_of('estimator', 'sample_time_s', 'filter_tau_s')}: sample_time_s ="
            f" {est.sample_time_s:g} s is too coarse for filter_tau_s = {est.filter_tau_s:g} s"
            " (need sample_time_s <= tau/2)"
        )
    current = log.torque_input in ("current", "current_unsigned")
    if current and log.torque_constant_nm_per_a <= 0:
        out.append(
            f"{where_of('log', 'torque_constant_nm_per_a', 'torque_input')}:"
            f" torque_constant_nm_per_a must be > 0 when torque_input is {log.torque_input}"
        )
    if log.encoder_input == "counts" and log.counts_per_rev <= 0:
        out.append(
            f"{where_of('log', 'counts_per_rev', 'encoder_input')}: counts_per_rev must be > 0"
            " when encoder_input is counts"
        )
    required, optional = _column_keys(log)
    because = {"voltage": "torque_input", "motor_torque": "drive", "motor_encoder": "drive"}
    for key in required:
        names = _column_names(getattr(log, key))
        if not names or not all(c.strip() for c in names):
            cause = because.get(key)
            reason = f"{cause}: {getattr(log, cause)} needs it" if cause else "it is required"
            named = at("log", key, *([cause] if cause else []))
            subject = "" if named == key else f"log.{key} "
            out.append(f"{where('log', named)}: {subject}must name a column ({reason})")
    seen: dict[str, str] = {}
    for key in required + optional:
        for column in _column_names(getattr(log, key)):
            if column and column in seen:
                named = at("log", key, seen[column])
                other = seen[column] if named == key else key
                out.append(
                    f"{where('log', named)}: column '{column}' is already mapped to"
                    f" log.{other}; each input needs its own column"
                )
            seen.setdefault(column, key)
    left, right = _column_names(mcap.left_joint), _column_names(mcap.right_joint)
    for key, names in (("left_joint", left), ("right_joint", right)):
        if not all(n.strip() for n in names) or len(set(names)) < len(names):
            out.append(f"{where('mcap', key)}: each driven wheel needs its own joint name")
    for joint in dict.fromkeys(j for j in right if j in left):
        named = at("mcap", "right_joint", "left_joint")
        other = "left_joint" if named == "right_joint" else "right_joint"
        out.append(
            f"{where('mcap', named)}: '{joint}' is also mcap.{other};"
            f" the two driven wheels need their own joints"
        )
    if mcap.truth_joint and mcap.truth_joint in left + right:
        out.append(
            f"{where_of('mcap', 'truth_joint', 'left_joint', 'right_joint')}:"
            f" '{mcap.truth_joint}' is a driven wheel; truth needs an undriven wheel"
        )
    return out
