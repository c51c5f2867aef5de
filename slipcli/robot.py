"""The robot file: plant parameters (paper Table I), estimator settings and log mapping.

One schema below is the single source of keys, defaults, units and checks: loading
validates against it, and `slipcli robot show` renders it (with the user's values) as YAML
with a comment per key. The built-in robot is the schema's defaults: the paper's robot.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml

from slipcli.errors import ConfigError
from slipcli.robot_yaml import by_line, load_text, printable, read_robot_yaml, set_section_values

StartMode = Literal["auto", "rest", "moving", "wheel_speed"]
Side = Literal["motor", "wheel"]
TorqueInput = Literal["torque", "current", "current_unsigned", "power"]
EncoderInput = Literal["angle_rad", "counts", "velocity_rad_s", "velocity_mps"]
Drive = Literal["sides", "single"]
Auto = Literal["auto"]
Columns = str | tuple[str, ...]
TimeUnit = Literal["s", "ms", "us", "ns"]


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
    time_source: Literal["header", "log"] = "header"
    imu_topic: str = "/imu/data"


@dataclass(frozen=True)
class HeadingSettings:
    """Noise of the planar layer's heading filter and 2-D VO correction (estimation.heading)."""

    wheel_yaw_rate_noise_rad_per_sqrt_s: float = 2.0e-3
    wheel_yaw_rate_error_ratio: float = 0.05
    gyro_noise_rad_per_sqrt_s: float = 1.0e-3
    gyro_bias_walk_rad_s_per_sqrt_s: float = 1.0e-4
    vo_yaw_noise_rad: float = 5.0e-3
    vo_position_noise_m: float = 5.0e-3
    drift_ratio: float = 0.02


@dataclass(frozen=True)
class NoiseSettings:
    """Noise levels of the `kalman` / `smoothed` methods and the wheel_kf / wheel_rts
    baselines: a number, or "auto" (estimated per log from the VO innovations)."""

    vo_std_m: float | str = "auto"
    accel_mps2_per_rthz: float | str = "auto"
    fdr_walk_n_per_rts: float | str = "auto"
    wheel_speed_std_mps: float | str = "auto"
    slip_gain: float | str = "auto"
    zupt_std_mps: float | str = "auto"
    baseline_accel_mps2_per_rthz: float | str = "auto"
    baseline_wheel_speed_std_mps: float | str = "auto"
    slip_walk_mps_per_rts: float | str = "auto"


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


@dataclass(frozen=True)
class _Key:
    doc: str
    check: str = ""  # "pos" (> 0), "nonneg" (>= 0), "unit" (0 < v < 1), or "" (none)
    # An "auto_" prefix ("auto_pos") also accepts the text "auto"; "columns": a column name or
    # a list of them.
    choices: tuple[str, ...] = ()
    low: float | None = None  # physical range of a number, both ends included
    high: float | None = None

    def range_text(self) -> str:
        """The physical range as `robot show` prints it, e.g. "0.01 .. 1e+05"."""
        if self.low is None and self.high is None:
            return ""
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        return f"{low} .. {high}"


# Section name in the file -> (dataclass field on Robot, documentation per key).
_SCHEMA: dict[str, tuple[str, dict[str, _Key]]] = {
    "robot": (
        "plant",
        {
            "inertia_kgm2": _Key(
                "J, inertia seen from the motor side [kg m^2]", "pos", low=1e-9, high=100.0
            ),
            "viscous_nms_per_rad": _Key(
                "B, viscous friction, motor side [N m s/rad]", "nonneg", low=0.0, high=100.0
            ),
            "coulomb_nm": _Key(
                "T_fr, Coulomb friction, motor side [N m]", "nonneg", low=0.0, high=1e4
            ),
            "wheel_radius_m": _Key("r, wheel radius [m]", "pos", low=0.001, high=5.0),
            "gear_ratio": _Key("G, motor turns per wheel turn [-]", "pos", low=0.01, high=1e4),
            "mass_kg": _Key("M, robot mass [kg]", "pos", low=0.01, high=1e5),
            "driving_resistance_n": _Key(
                "F_dr, mean driving resistance [N]", "nonneg", low=0.0, high=1e6
            ),
            "driving_resistance_speed_ns_per_m": _Key(
                "b in F_dr + b |V|, speed-dependent resistance (0: constant, as the paper) [N s/m]",
                "nonneg",
                low=0.0,
                high=1e5,
            ),
            "track_width_m": _Key(
                "W, distance between the left and right wheels [m]", "pos", low=0.01, high=100.0
            ),
            "track_width_factor": _Key(
                "chi, effective track width over W (ICR factor; 1: differential drive,"
                " > 1: skid-steer) [-]",
                "pos",
                low=0.5,
                high=10.0,
            ),
            "turning_resistance_ns_per_rad": _Key(
                "c in F_dr + c |yaw rate|, turning resistance (skid-steer) [N s/rad]",
                "nonneg",
                low=0.0,
                high=100000.0,
            ),
            "coulomb_creep_rad_s": _Key(
                "motor speed below which T_fr is not fully developed; the observer takes the"
                " smallest friction consistent with the data there (0: full T_fr) [rad/s]",
                "nonneg",
                low=0.0,
                high=1e4,
            ),
            "torque_scale": _Key(
                "gain on the logged torque, after any current -> torque conversion"
                " (tune-fdr --torque-scale fits it) [-]",
                "pos",
                low=1e-3,
                high=1e3,
            ),
        },
    ),
    "estimator": (
        "estimator",
        {
            "sample_time_s": _Key(
                "T_2, the estimator's uniform time step [s]; auto: filter_tau_s / 10",
                "auto_pos",
                low=1e-5,
                high=1.0,
            ),
            "filter_tau_s": _Key(
                "tau of the observer's first-order filters [s]; auto: the larger of 10 ms and"
                " 3 log sample periods (median)",
                "auto_pos",
                low=1e-4,
                high=10.0,
            ),
            "epsilon_mps": _Key(
                "epsilon of eq. (4), the smallest denominator [m/s]", "pos", low=1e-6, high=1.0
            ),
            "start": _Key(
                "auto: from rest if the log starts at rest, else moving with no slip;"
                " rest; moving; wheel_speed: start once V_w reaches start_wheel_speed_mps",
                choices=("auto", "rest", "moving", "wheel_speed"),
            ),
            "start_wheel_speed_mps": _Key(
                "wheel speed that starts the estimator [m/s]", "pos", low=1e-4, high=10.0
            ),
            "gamma_1": _Key(
                "share of the VO error put on velocity, eq. (18) [-]", "unit", low=0.0, high=1.0
            ),
            "gamma_2": _Key(
                "share of the VO error put on F_dr, eq. (19) [-]", "unit", low=0.0, high=1.0
            ),
            "max_gap_s": _Key(
                "longest gap between log samples bridged by interpolation [s]; auto: the larger"
                " of 0.1 s and 5 log sample periods (median)",
                "auto_pos",
                low=1e-4,
                high=3600.0,
            ),
        },
    ),
    "log": (
        "log",
        {
            "time": _Key("time column"),
            "time_unit": _Key("unit of the time column", choices=("s", "ms", "us", "ns")),
            "torque_left": _Key(
                "left torque (or current) column, or a list of columns (summed: one per motor)",
                "columns",
            ),
            "torque_right": _Key("right torque (or current) column(s)", "columns"),
            "torque_side": _Key(
                "torque given at the motor or at the wheel", choices=("motor", "wheel")
            ),
            "torque_input": _Key(
                "torque [N m]; current [A] times torque_constant_nm_per_a; current_unsigned:"
                " |current| [A] signed by the wheel's direction; power: current [A] times the"
                " voltage column [V] times efficiency over the motor speed",
                choices=("torque", "current", "current_unsigned", "power"),
            ),
            "torque_constant_nm_per_a": _Key(
                "motor torque constant, for current input [N m/A]", "nonneg", low=0.0, high=100.0
            ),
            "encoder_left": _Key(
                "left encoder column, or a list of columns (averaged: one per wheel)", "columns"
            ),
            "encoder_right": _Key("right encoder column(s)", "columns"),
            "encoder_side": _Key(
                "encoder at the motor or at the wheel", choices=("motor", "wheel")
            ),
            "encoder_input": _Key(
                "cumulative angle [rad], counts (with counts_per_rev), angular velocity [rad/s],"
                " or wheel surface speed [m/s] (velocity_mps: wheel side by definition)",
                choices=("angle_rad", "counts", "velocity_rad_s", "velocity_mps"),
            ),
            "counts_per_rev": _Key(
                "encoder counts per revolution, for counts input",
                "nonneg",
                low=0.0,
                high=1e9,
            ),
            "vo_x": _Key("visual odometry x column [m] (empty on rows without a pose)"),
            "vo_y": _Key("visual odometry y column [m]"),
            "vo_yaw": _Key("visual odometry yaw column [rad]"),
            "truth_x": _Key("ground-truth position column [m] (optional)"),
            "truth_v": _Key("ground-truth velocity column [m/s] (optional)"),
            "drive": _Key(
                "sides: a motor (or motors) per side, columns per side; single: one motor drives"
                " all wheels (motor_torque, motor_encoder; plant values per half of it)",
                choices=("sides", "single"),
            ),
            "motor_torque": _Key("the one motor's torque (or current) column, drive: single"),
            "motor_encoder": _Key("the one motor's encoder column, drive: single"),
            "no_load_current_a": _Key(
                "no-load current, taken off the current against the motion [A] (current inputs;"
                " the same as coulomb_nm = K_t I_0: use one of the two)",
                "nonneg",
                low=0.0,
                high=1e4,
            ),
            "voltage": _Key("supply voltage column [V], for torque_input: power"),
            "efficiency": _Key(
                "motor + drive efficiency, for torque_input: power [-]", "pos", low=0.01, high=1.0
            ),
            "imu_accel_x": _Key("IMU forward acceleration column [m/s^2] (optional)"),
            "imu_gyro_z": _Key("IMU yaw rate column [rad/s] (optional)"),
        },
    ),
    "mcap": (
        "mcap",
        {
            "joint_topic": _Key("JointState topic with the wheel encoders (and effort = torque)"),
            "left_joint": _Key(
                "joint name of the left driven wheel, or a list of them (four-wheel skid-steer:"
                " [front_left, rear_left]; efforts summed, positions averaged)",
                "columns",
            ),
            "right_joint": _Key("joint name(s) of the right driven wheel(s)", "columns"),
            "joint_side": _Key(
                "JointState position/effort at the wheel (ROS convention) or at the motor",
                choices=("motor", "wheel"),
            ),
            "torque_topic": _Key(
                "optional commanded torque topic, Float64MultiArray [left, right];"
                " empty: JointState effort"
            ),
            "torque_side": _Key(
                "torque_topic values at the wheel or motor", choices=("motor", "wheel")
            ),
            "vo_topic": _Key("VO topic: Odometry, PoseStamped or PoseWithCovarianceStamped"),
            "truth_topic": _Key(
                "optional truth topic: Odometry, or JointState of an undriven wheel"
            ),
            "truth_joint": _Key("joint name of the undriven truth wheel (JointState truth)"),
            "truth_wheel_radius_m": _Key(
                "radius of the undriven truth wheel [m]", "nonneg", low=0.0, high=5.0
            ),
            "time_source": _Key(
                "header: message header.stamp (default); log: the recorder's log time",
                choices=("header", "log"),
            ),
            "imu_topic": _Key(
                "optional sensor_msgs/Imu topic: linear_acceleration.x (forward) and"
                " angular_velocity.z (yaw rate); the default is read if present; empty: none"
            ),
        },
    ),
    "noise": (
        "noise",
        {
            "vo_std_m": _Key(
                "VO position noise, 1-sigma [m]; auto: the VO message covariance, else from the log"
                " (the scatter of VO minus wheel odometry)",
                "auto_pos",
                low=1e-06,
                high=100.0,
            ),
            "accel_mps2_per_rthz": _Key(
                "kalman: white acceleration density, the force model's error [m/s^2/sqrt(Hz)]",
                "auto_pos",
                low=1e-06,
                high=100.0,
            ),
            "fdr_walk_n_per_rts": _Key(
                "kalman: random-walk density of F_dr [N/sqrt(s)]",
                "auto_pos",
                low=1e-06,
                high=10000.0,
            ),
            "wheel_speed_std_mps": _Key(
                "kalman: wheel-speed measurement noise at no slip, 1-sigma [m/s]",
                "auto_pos",
                low=1e-06,
                high=10.0,
            ),
            "slip_gain": _Key(
                "kalman: wheel-speed std grows by slip_gain * |V_w - V_hat| [-]",
                "auto_nonneg",
                low=0.0,
                high=100.0,
            ),
            "zupt_std_mps": _Key(
                "kalman: zero-velocity update at rest, 1-sigma [m/s]; auto: 1 mm/s",
                "auto_pos",
                low=1e-06,
                high=1.0,
            ),
            "baseline_accel_mps2_per_rthz": _Key(
                "wheel_kf/wheel_rts: white acceleration density [m/s^2/sqrt(Hz)]",
                "auto_pos",
                low=1e-06,
                high=100.0,
            ),
            "baseline_wheel_speed_std_mps": _Key(
                "wheel_kf/wheel_rts: wheel-speed measurement noise, 1-sigma [m/s]",
                "auto_pos",
                low=1e-06,
                high=10.0,
            ),
            "slip_walk_mps_per_rts": _Key(
                "kalman: random-walk density of the slip velocity V_w - V [m/s/sqrt(s)]",
                "auto_pos",
                low=1e-06,
                high=10.0,
            ),
        },
    ),
    "heading": (
        "heading",
        {
            "wheel_yaw_rate_noise_rad_per_sqrt_s": _Key(
                "wheel yaw rate noise density, floor [rad/sqrt(s)]", "pos", low=1e-06, high=10.0
            ),
            "wheel_yaw_rate_error_ratio": _Key(
                "wheel yaw rate error per unit of yaw rate (slip, ICR) [-]",
                "nonneg",
                low=0.0,
                high=10.0,
            ),
            "gyro_noise_rad_per_sqrt_s": _Key(
                "gyro angle random walk [rad/sqrt(s)]", "pos", low=1e-07, high=10.0
            ),
            "gyro_bias_walk_rad_s_per_sqrt_s": _Key(
                "gyro bias random walk [rad/s/sqrt(s)]", "pos", low=1e-08, high=10.0
            ),
            "vo_yaw_noise_rad": _Key(
                "1-sigma noise of a VO pose's yaw [rad]", "pos", low=1e-06, high=3.2
            ),
            "vo_position_noise_m": _Key(
                "1-sigma noise of a VO pose's x and y [m]", "pos", low=1e-06, high=100.0
            ),
            "drift_ratio": _Key(
                "2-D dead-reckoning drift per metre travelled [m/m]", "pos", low=1e-06, high=10.0
            ),
        },
    ),
}
_TOP_KEYS = ("name", *_SCHEMA)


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


def robot_from_mapping(data: Any, source: str, lines: dict[tuple[str, ...], int]) -> Robot:
    """Validate a parsed robot file against the schema and build a Robot.

    Every problem is collected; a RobotFileError lists them all (its message: the first).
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
        problems += _check_consistency(robot, where)
    except ConfigError as exc:  # a check written as `raise` still reports
        problems.append(str(exc))
    if problems:
        raise RobotFileError(problems, source)
    return robot


def _check_consistency(robot: Robot, where: Any) -> list[str]:
    """Problems between keys (each key alone is already in range)."""
    out = []
    est, log, mcap = robot.estimator, robot.log, robot.mcap
    if abs(est.gamma_1 + est.gamma_2 - 1.0) > 1e-9:
        out.append(
            f"{where('estimator', 'gamma_2')}: gamma_1 + gamma_2 must be 1 (eq. (18), (19)),"
            f" got {est.gamma_1:g} + {est.gamma_2:g} = {est.gamma_1 + est.gamma_2:g}"
        )
    numbers = all(isinstance(v, float) for v in (est.sample_time_s, est.filter_tau_s))
    if numbers and est.sample_time_s > est.filter_tau_s / 2:
        out.append(
            f"{where('estimator', 'sample_time_s')}: {est.sample_time_s:g} s is too coarse for"
            f" filter_tau_s = {est.filter_tau_s:g} s (need sample_time_s <= tau/2)"
        )
    current = log.torque_input in ("current", "current_unsigned")
    if current and log.torque_constant_nm_per_a <= 0:
        out.append(
            f"{where('log', 'torque_constant_nm_per_a')}: must be > 0 when torque_input is"
            f" {log.torque_input}"
        )
    if log.torque_input == "power" and not log.voltage:
        out.append(f"{where('log', 'voltage')}: name the voltage column for torque_input: power")
    if log.encoder_input == "counts" and log.counts_per_rev <= 0:
        out.append(f"{where('log', 'counts_per_rev')}: must be > 0 when encoder_input is counts")
    required, optional = _column_keys(log)
    for key in required:
        names = _column_names(getattr(log, key))
        if not names or not all(c.strip() for c in names):
            out.append(f"{where('log', key)}: must name a column (it is required)")
    seen: dict[str, str] = {}
    for key in required + optional:
        for column in _column_names(getattr(log, key)):
            if column and column in seen:
                out.append(
                    f"{where('log', key)}: column '{column}' is already mapped to"
                    f" log.{seen[column]}; each input needs its own column"
                )
            seen.setdefault(column, key)
    left, right = _column_names(mcap.left_joint), _column_names(mcap.right_joint)
    for key, names in (("left_joint", left), ("right_joint", right)):
        if not all(n.strip() for n in names) or len(set(names)) < len(names):
            out.append(f"{where('mcap', key)}: each driven wheel needs its own joint name")
    for joint in dict.fromkeys(j for j in right if j in left):
        out.append(
            f"{where('mcap', 'right_joint')}: '{joint}' is also mcap.left_joint;"
            f" the two driven wheels need their own joints"
        )
    if mcap.truth_joint and mcap.truth_joint in left + right:
        out.append(
            f"{where('mcap', 'truth_joint')}: '{mcap.truth_joint}' is a driven wheel;"
            f" truth needs an undriven wheel"
        )
    return out


def load_robot(path: str | Path | None) -> Robot:
    """Load and validate a robot file; None gives the built-in robot (paper Table I).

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
    """A copy of `robot` with command-line overrides applied."""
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
    documentation as a comment. Values are rounded to SIGNIFICANT_DIGITS.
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
