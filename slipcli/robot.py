"""The robot file: plant parameters (paper Table I), estimator settings and log mapping.

One schema (`robot_schema._SCHEMA`, checked by `robot_checks`) is the single source of keys,
units and checks: loading validates against it, and `slipcli robot show` renders it (with the
user's values) as YAML with a comment per key. The built-in robot is the dataclasses'
defaults: the paper's robot.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from slipcli.choices import (
    Drive,
    EncoderInput,
    Side,
    StartMode,
    TimeSource,
    TimeUnit,
    TorqueInput,
)
from slipcli.errors import ConfigError
from slipcli.robot_checks import _check_consistency, _coerce
from slipcli.robot_schema import _SCHEMA, _TOP_KEYS, _Key
from slipcli.robot_yaml import by_line, load_text, printable, read_robot_yaml, set_section_values

Auto = Literal["auto"]
Columns = str | tuple[str, ...]


@dataclass(frozen=True)
class Plant:
    """Paper Table I, motor side, plus the mean driving resistance F_dr."""

    inertia_kgm2: float = 4.8e-6
    viscous_nms_per_rad: float = 6.3e-5
    coulomb_nm: float = 2.3e-2
    wheel_radius_m: float = 5.0e-2
    gear_ratio: float = 31.0
    mass_kg: float = 30.6
    driving_resistance_n: float = 16.0
    driving_resistance_speed_ns_per_m: float = 0.0
    track_width_m: float = 0.4
    track_width_factor: float = 1.0
    turning_resistance_ns_per_rad: float = 0.0
    # Below this motor speed Coulomb friction is not fully developed (Stribeck, creep).
    coulomb_creep_rad_s: float = 1.5
    torque_scale: float = 1.0

    @property
    def r_over_g_m(self) -> float:
        """r/G of eq. (3): wheel surface speed per motor rad/s."""
        return self.wheel_radius_m / self.gear_ratio


@dataclass(frozen=True)
class EstimatorSettings:
    sample_time_s: float | Auto = "auto"
    filter_tau_s: float | Auto = "auto"
    epsilon_mps: float = 1.0e-2
    start: StartMode = "auto"
    start_wheel_speed_mps: float = 0.15
    gamma_1: float = 0.5
    gamma_2: float = 0.5
    max_gap_s: float | Auto = "auto"


@dataclass(frozen=True)
class LogMapping:
    time: str = "t"
    time_unit: TimeUnit = "s"
    torque_left: Columns = "torque_l"
    torque_right: Columns = "torque_r"
    torque_side: Side = "motor"
    torque_input: TorqueInput = "torque"
    torque_constant_nm_per_a: float = 0.0
    encoder_left: Columns = "enc_l"
    encoder_right: Columns = "enc_r"
    encoder_side: Side = "motor"
    encoder_input: EncoderInput = "angle_rad"
    counts_per_rev: float = 0.0
    vo_x: str = "vo_x"
    vo_y: str = "vo_y"
    vo_yaw: str = "vo_yaw"
    truth_x: str = "gt_x"
    truth_v: str = "gt_v"
    drive: Drive = "sides"
    motor_torque: str = "torque"
    motor_encoder: str = "enc"
    no_load_current_a: float = 0.0
    voltage: str = ""
    efficiency: float = 1.0
    imu_accel_x: str = "imu_ax"
    imu_gyro_z: str = "imu_wz"


@dataclass(frozen=True)
class McapMapping:
    """Where slipcli's inputs live in an MCAP file or ROS 2 bag."""

    joint_topic: str = "/joint_states"
    left_joint: Columns = "left_wheel_joint"
    right_joint: Columns = "right_wheel_joint"
    joint_side: Side = "wheel"
    torque_topic: str = ""
    torque_side: Side = "wheel"
    vo_topic: str = "/vo/odom"
    truth_topic: str = "/ground_truth/odom"
    truth_joint: str = ""
    truth_wheel_radius_m: float = 0.0
    time_source: TimeSource = "header"
    imu_topic: str = "/imu/data"


@dataclass(frozen=True)
class HeadingSettings:
    """Noise of the planar layer's heading filter and 2-D VO correction (estimation.heading):
    a number, or "auto" (fitted per log to the VO yaw innovations)."""

    wheel_yaw_rate_noise_rad_per_sqrt_s: float | str = "auto"
    wheel_yaw_rate_error_ratio: float | str = "auto"
    gyro_noise_rad_per_sqrt_s: float | str = "auto"
    gyro_bias_walk_rad_s_per_sqrt_s: float = 1.0e-4
    vo_yaw_noise_rad: float | str = "auto"
    vo_position_noise_m: float = 5.0e-3
    drift_ratio: float = 0.02
    wheel_yaw_scale_walk_per_sqrt_s: float | str = "auto"


@dataclass(frozen=True)
class NoiseSettings:
    """Noise levels of the `kalman` / `smoothed` methods and the wheel_kf / wheel_rts
    baselines: a number, or "auto" (estimated per log from the VO innovations)."""

    vo_std_m: float | str = "auto"
    vo_delay_s: float | str = "auto"
    accel_mps2_per_rthz: float | str = "auto"
    fdr_walk_n_per_rts: float | str = "auto"
    wheel_speed_std_mps: float | str = "auto"
    slip_gain: float | str = "auto"
    zupt_std_mps: float | str = "auto"
    baseline_accel_mps2_per_rthz: float | str = "auto"
    baseline_wheel_speed_std_mps: float | str = "auto"
    slip_walk_per_rts: float | str = "auto"
    imu_accel_mps2_per_rthz: float | str = "auto"


@dataclass(frozen=True)
class Robot:
    name: str = "paper-table-1"
    plant: Plant = Plant()
    estimator: EstimatorSettings = EstimatorSettings()
    log: LogMapping = LogMapping()
    mcap: McapMapping = McapMapping()
    source: str = "<built-in>"
    noise: NoiseSettings = NoiseSettings()
    heading: HeadingSettings = HeadingSettings()


class RobotFileError(ConfigError):
    """A robot file with problems; `problems` holds every one, the message the first."""

    def __init__(self, problems: list[str], source: str):
        self.problems = list(problems)
        more = len(self.problems) - 1
        hint = f" (and {more} more; `slipcli robot check {source}` lists all)" if more else ""
        super().__init__(self.problems[0] + hint)


def _did_you_mean(word: str, choices: tuple[str, ...] | list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return f"{hint} Known keys: {', '.join(choices)}"


def robot_from_mapping(data: Any, source: str, lines: dict[tuple[str, ...], int]) -> Robot:
    """Validate a parsed robot file (`data`) against the schema and build a Robot.

    Every problem is collected; a RobotFileError lists them all (its message: the first).
    source: the file's name in messages; lines: each key path's line in it.
    """

    def where(*path: str) -> str:
        line = lines.get(path)
        key = printable(".".join(path))
        return f"{source}:{line}: {key}" if line else f"{source}: {key}"

    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise RobotFileError(
            [f"{source}: expected a mapping of sections ({', '.join(_TOP_KEYS)})"], source
        )
    problems: list[str] = []
    base = Robot()
    fields: dict[str, Any] = {"source": source}
    for top, value in data.items():
        top = str(top)
        if top not in _TOP_KEYS:
            problems.append(f"{where(top)}: unknown section{_did_you_mean(top, _TOP_KEYS)}")
            continue
        if top == "name":
            try:
                fields["name"] = _coerce(value, "", _Key("name"), where(top))
            except ConfigError as exc:
                problems.append(str(exc))
            continue
        attr, keys = _SCHEMA[top]
        if value is None:
            continue
        if not isinstance(value, dict):
            problems.append(f"{where(top)}: expected a mapping of keys, got {value!r}")
            continue
        current = getattr(base, attr)
        updates = {}
        for key, sub in value.items():
            key = str(key)
            if key not in keys:
                problems.append(f"{where(top, key)}: unknown key{_did_you_mean(key, list(keys))}")
                continue
            try:
                updates[key] = _coerce(sub, getattr(current, key), keys[key], where(top, key))
            except ConfigError as exc:
                problems.append(str(exc))
        fields[attr] = dataclasses.replace(current, **updates)
    robot = dataclasses.replace(base, **fields)
    try:
        problems += _check_consistency(robot, where, lines)
    except ConfigError as exc:  # a check written as `raise` still reports
        problems.append(str(exc))
    if problems:
        raise RobotFileError(problems, source)
    return robot


def load_robot(path: str | Path | None) -> Robot:
    """Load and validate the robot file at `path`; None gives the built-in robot (paper
    Table I).

    Raises RobotFileError listing every problem (`file:line: key: problem`).
    """
    if path is None:
        return Robot()
    path = Path(path)
    data, lines, twice = read_robot_yaml(path)
    name = printable(str(path))
    try:
        robot = robot_from_mapping(data, name, lines)
    except RobotFileError as exc:
        raise RobotFileError(by_line(twice + exc.problems, name), name) from None
    if twice:
        raise RobotFileError(twice, name)
    return robot


def _yaml_scalar(value: Any) -> str:
    value = list(value) if isinstance(value, tuple) else value
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def _comment(spec: _Key) -> str:
    """A key's doc and, for numbers with a range, the range checked at load."""
    return f"{spec.doc}; range {spec.range_text()}" if spec.range_text() else spec.doc


SIGNIFICANT_DIGITS = 6  # numbers slipcli writes into a robot file (a fit's 1e-6 is noise)


def render_robot(robot: Robot) -> str:
    """The effective robot file as YAML, every key present with its unit and meaning."""
    out = [
        "# slipcli robot file (all keys shown; defaults are the paper's Table I robot).",
        "# Angles, torques and inertia are motor side unless a *_side key says otherwise.",
        f"name: {_yaml_scalar(robot.name)}",
    ]
    for section, (attr, keys) in _SCHEMA.items():
        values = getattr(robot, attr)
        out.append(f"{section}:")
        for key, spec in keys.items():
            out.append(f"  {key}: {_yaml_scalar(getattr(values, key))}  # {_comment(spec)}")
    return "\n".join(out) + "\n"


def with_overrides(robot: Robot, *, driving_resistance_n: float | None = None) -> Robot:
    """A copy of `robot` with command-line overrides applied: driving_resistance_n (--fdr),
    None to keep the file's.
    """
    if driving_resistance_n is None:
        return robot
    if not driving_resistance_n >= 0:
        raise ConfigError(f"--fdr must be >= 0 N, got {driving_resistance_n:g}")
    high = _SCHEMA["robot"][1]["driving_resistance_n"].high
    if high is not None and not driving_resistance_n <= high:  # also inf
        raise ConfigError(f"--fdr must be at most {high:g} N, got {driving_resistance_n:g}")
    plant = dataclasses.replace(robot.plant, driving_resistance_n=float(driving_resistance_n))
    return dataclasses.replace(robot, plant=plant)


def set_plant_values(text: str, values: dict[str, float], source: str = "<robot file>") -> str:
    """`text` (a robot file) with `robot:` keys set to `values`, everything else untouched.

    Edits only the value on each key's line, so the user's comments and layout survive;
    a missing key is added under the `robot:` section (added too if missing) with its
    documentation as a comment. Values are rounded to SIGNIFICANT_DIGITS. `source` names
    the file in the check that the result is still valid.
    """
    docs = _SCHEMA["robot"][1]
    rendered = {
        key: (_yaml_scalar(float(f"{float(v):.{SIGNIFICANT_DIGITS}g}")), _comment(docs[key]))
        for key, v in values.items()
    }
    out = set_section_values(text, "robot", rendered)
    data, lines, _ = load_text(out)
    robot_from_mapping(data, source, lines)  # still a valid file
    return out
