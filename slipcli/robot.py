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

StartMode = Literal["auto", "rest", "moving", "wheel_speed"]
Side = Literal["motor", "wheel"]
TorqueInput = Literal["torque", "current"]
EncoderInput = Literal["angle_rad", "counts", "velocity_rad_s"]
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
    torque_scale: float = 1.0

    @property
    def r_over_g_m(self) -> float:
        """r/G of eq. (3): wheel surface speed per motor rad/s."""
        return self.wheel_radius_m / self.gear_ratio


@dataclass(frozen=True)
class EstimatorSettings:
    sample_time_s: float = 1.0e-3
    filter_tau_s: float = 1.0e-2
    epsilon_mps: float = 1.0e-2
    start: StartMode = "auto"
    start_wheel_speed_mps: float = 0.15
    gamma_1: float = 0.5
    gamma_2: float = 0.5
    max_gap_s: float = 0.1


@dataclass(frozen=True)
class LogMapping:
    time: str = "t"
    time_unit: TimeUnit = "s"
    torque_left: str = "torque_l"
    torque_right: str = "torque_r"
    torque_side: Side = "motor"
    torque_input: TorqueInput = "torque"
    torque_constant_nm_per_a: float = 0.0
    encoder_left: str = "enc_l"
    encoder_right: str = "enc_r"
    encoder_side: Side = "motor"
    encoder_input: EncoderInput = "angle_rad"
    counts_per_rev: float = 0.0
    vo_x: str = "vo_x"
    vo_y: str = "vo_y"
    vo_yaw: str = "vo_yaw"
    truth_x: str = "gt_x"
    truth_v: str = "gt_v"


@dataclass(frozen=True)
class McapMapping:
    """Where slipcli's inputs live in an MCAP file or ROS 2 bag."""

    joint_topic: str = "/joint_states"
    left_joint: str = "left_wheel_joint"
    right_joint: str = "right_wheel_joint"
    joint_side: Side = "wheel"
    torque_topic: str = ""
    torque_side: Side = "wheel"
    vo_topic: str = "/vo/odom"
    truth_topic: str = "/ground_truth/odom"
    truth_joint: str = ""
    truth_wheel_radius_m: float = 0.0
    time_source: Literal["header", "log"] = "header"


@dataclass(frozen=True)
class Robot:
    name: str = "paper-table-1"
    plant: Plant = Plant()
    estimator: EstimatorSettings = EstimatorSettings()
    log: LogMapping = LogMapping()
    mcap: McapMapping = McapMapping()
    source: str = "<built-in>"


@dataclass(frozen=True)
class _Key:
    doc: str
    check: str = ""  # "pos" (> 0), "nonneg" (>= 0), "unit" (0 < v < 1), or "" (none)
    choices: tuple[str, ...] = ()


# Section name in the file -> (dataclass field on Robot, documentation per key).
_SCHEMA: dict[str, tuple[str, dict[str, _Key]]] = {
    "robot": (
        "plant",
        {
            "inertia_kgm2": _Key("J, inertia seen from the motor side [kg m^2]", "pos"),
            "viscous_nms_per_rad": _Key("B, viscous friction, motor side [N m s/rad]", "nonneg"),
            "coulomb_nm": _Key("T_fr, Coulomb friction, motor side [N m]", "nonneg"),
            "wheel_radius_m": _Key("r, wheel radius [m]", "pos"),
            "gear_ratio": _Key("G, motor turns per wheel turn [-]", "pos"),
            "mass_kg": _Key("M, robot mass [kg]", "pos"),
            "driving_resistance_n": _Key("F_dr, mean driving resistance [N]", "nonneg"),
            "driving_resistance_speed_ns_per_m": _Key(
                "b in F_dr + b |V|, speed-dependent resistance (0: constant, as the paper) [N s/m]",
                "nonneg",
            ),
            "torque_scale": _Key(
                "gain on the logged torque, after any current -> torque conversion"
                " (tune-fdr --torque-scale fits it) [-]",
                "pos",
            ),
        },
    ),
    "estimator": (
        "estimator",
        {
            "sample_time_s": _Key("T_2, the estimator's uniform time step [s]", "pos"),
            "filter_tau_s": _Key("tau of the observer's first-order filters [s]", "pos"),
            "epsilon_mps": _Key("epsilon of eq. (4), the smallest denominator [m/s]", "pos"),
            "start": _Key(
                "auto: from rest if the log starts at rest, else moving with no slip;"
                " rest; moving; wheel_speed: start once V_w reaches start_wheel_speed_mps",
                choices=("auto", "rest", "moving", "wheel_speed"),
            ),
            "start_wheel_speed_mps": _Key("wheel speed that starts the estimator [m/s]", "pos"),
            "gamma_1": _Key("share of the VO error put on velocity, eq. (18) [-]", "unit"),
            "gamma_2": _Key("share of the VO error put on F_dr, eq. (19) [-]", "unit"),
            "max_gap_s": _Key(
                "longest gap between log samples bridged by interpolation [s]", "pos"
            ),
        },
    ),
    "log": (
        "log",
        {
            "time": _Key("time column"),
            "time_unit": _Key("unit of the time column", choices=("s", "ms", "us", "ns")),
            "torque_left": _Key("left wheel torque (or current) column"),
            "torque_right": _Key("right wheel torque (or current) column"),
            "torque_side": _Key(
                "torque given at the motor or at the wheel", choices=("motor", "wheel")
            ),
            "torque_input": _Key(
                "torque [N m], or motor current [A] times torque_constant_nm_per_a",
                choices=("torque", "current"),
            ),
            "torque_constant_nm_per_a": _Key(
                "motor torque constant, for current input [N m/A]", "nonneg"
            ),
            "encoder_left": _Key("left encoder column"),
            "encoder_right": _Key("right encoder column"),
            "encoder_side": _Key(
                "encoder at the motor or at the wheel", choices=("motor", "wheel")
            ),
            "encoder_input": _Key(
                "cumulative angle [rad], counts (with counts_per_rev), or angular velocity [rad/s]",
                choices=("angle_rad", "counts", "velocity_rad_s"),
            ),
            "counts_per_rev": _Key("encoder counts per revolution, for counts input", "nonneg"),
            "vo_x": _Key("visual odometry x column [m] (empty on rows without a pose)"),
            "vo_y": _Key("visual odometry y column [m]"),
            "vo_yaw": _Key("visual odometry yaw column [rad]"),
            "truth_x": _Key("ground-truth position column [m] (optional)"),
            "truth_v": _Key("ground-truth velocity column [m/s] (optional)"),
        },
    ),
    "mcap": (
        "mcap",
        {
            "joint_topic": _Key("JointState topic with the wheel encoders (and effort = torque)"),
            "left_joint": _Key("joint name of the left driven wheel"),
            "right_joint": _Key("joint name of the right driven wheel"),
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
            "truth_wheel_radius_m": _Key("radius of the undriven truth wheel [m]", "nonneg"),
            "time_source": _Key(
                "header: message header.stamp (default); log: the recorder's log time",
                choices=("header", "log"),
            ),
        },
    ),
}
_TOP_KEYS = ("name", *_SCHEMA)


def _line_map(text: str) -> dict[tuple[str, ...], int]:
    """Map each key path in a YAML document to its 1-based line number."""
    lines: dict[tuple[str, ...], int] = {}

    def walk(node: yaml.Node, path: tuple[str, ...]) -> None:
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                sub = (*path, str(key_node.value))
                lines[sub] = key_node.start_mark.line + 1
                walk(value_node, sub)

    root = yaml.compose(text, Loader=yaml.SafeLoader)
    if root is not None:
        walk(root, ())
    return lines


def _did_you_mean(word: str, choices: tuple[str, ...] | list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=1)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return f"{hint} Known keys: {', '.join(choices)}"


def _coerce(value: Any, default: Any, key: _Key, where: str) -> Any:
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
    return value


def robot_from_mapping(data: Any, source: str, lines: dict[tuple[str, ...], int]) -> Robot:
    """Validate a parsed robot file against the schema and build a Robot."""

    def where(*path: str) -> str:
        line = lines.get(path)
        return f"{source}:{line}: {'.'.join(path)}" if line else f"{source}: {'.'.join(path)}"

    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping of sections ({', '.join(_TOP_KEYS)})")
    base = Robot()
    fields: dict[str, Any] = {"source": source}
    for top, value in data.items():
        top = str(top)
        if top not in _TOP_KEYS:
            raise ConfigError(f"{where(top)}: unknown section{_did_you_mean(top, _TOP_KEYS)}")
        if top == "name":
            fields["name"] = _coerce(value, "", _Key("name"), where(top))
            continue
        attr, keys = _SCHEMA[top]
        if value is None:
            continue
        if not isinstance(value, dict):
            raise ConfigError(f"{where(top)}: expected a mapping of keys, got {value!r}")
        current = getattr(base, attr)
        updates = {}
        for key, sub in value.items():
            key = str(key)
            if key not in keys:
                raise ConfigError(f"{where(top, key)}: unknown key{_did_you_mean(key, list(keys))}")
            updates[key] = _coerce(sub, getattr(current, key), keys[key], where(top, key))
        fields[attr] = dataclasses.replace(current, **updates)
    robot = dataclasses.replace(base, **fields)
    _check_consistency(robot, where)
    return robot


def _check_consistency(robot: Robot, where: Any) -> None:
    est, log = robot.estimator, robot.log
    if abs(est.gamma_1 + est.gamma_2 - 1.0) > 1e-9:
        raise ConfigError(
            f"{where('estimator', 'gamma_2')}: gamma_1 + gamma_2 must be 1 (eq. (18), (19)),"
            f" got {est.gamma_1:g} + {est.gamma_2:g} = {est.gamma_1 + est.gamma_2:g}"
        )
    if est.sample_time_s > est.filter_tau_s / 2:
        raise ConfigError(
            f"{where('estimator', 'sample_time_s')}: {est.sample_time_s:g} s is too coarse for"
            f" filter_tau_s = {est.filter_tau_s:g} s (need sample_time_s <= tau/2)"
        )
    if log.torque_input == "current" and log.torque_constant_nm_per_a <= 0:
        raise ConfigError(
            f"{where('log', 'torque_constant_nm_per_a')}: must be > 0 when torque_input is current"
        )
    if log.encoder_input == "counts" and log.counts_per_rev <= 0:
        raise ConfigError(
            f"{where('log', 'counts_per_rev')}: must be > 0 when encoder_input is counts"
        )


def load_robot(path: str | Path | None) -> Robot:
    """Load and validate a robot file; None gives the built-in robot (paper Table I)."""
    if path is None:
        return Robot()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: robot file not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a robot YAML file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read robot file: {exc}") from None
    try:
        data = yaml.safe_load(text)
        lines = _line_map(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}{line}: YAML syntax error: {problem}") from None
    return robot_from_mapping(data, str(path), lines)


def _yaml_scalar(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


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
            out.append(f"  {key}: {_yaml_scalar(getattr(values, key))}  # {spec.doc}")
    return "\n".join(out) + "\n"


def with_overrides(robot: Robot, *, driving_resistance_n: float | None = None) -> Robot:
    """A copy of `robot` with command-line overrides applied."""
    if driving_resistance_n is None:
        return robot
    if not driving_resistance_n >= 0:
        raise ConfigError(f"--fdr must be >= 0 N, got {driving_resistance_n:g}")
    plant = dataclasses.replace(robot.plant, driving_resistance_n=float(driving_resistance_n))
    return dataclasses.replace(robot, plant=plant)


def set_plant_values(text: str, values: dict[str, float], source: str = "<robot file>") -> str:
    """`text` (a robot file) with `robot:` keys set to `values`, everything else untouched.

    Edits only the value on each key's line, so the user's comments and layout survive;
    a missing key is added under the `robot:` section (added too if missing).
    """
    lines = text.splitlines()
    where = _line_map(text) if text.strip() else {}
    for key, value in values.items():
        rendered = _yaml_scalar(float(value))
        line = where.get(("robot", key))
        if line is not None:
            old = lines[line - 1]
            head, _, rest = old.partition(":")
            comment = rest[rest.index("#") :] if "#" in rest else ""
            lines[line - 1] = f"{head}: {rendered}" + (f"  {comment}" if comment else "")
            continue
        section = where.get(("robot",))
        if section is None:
            lines += ["robot:", f"  {key}: {rendered}"]
            where = _line_map("\n".join(lines) + "\n")
            continue
        children = [n for path, n in where.items() if path[:1] == ("robot",) and len(path) == 2]
        indent = "  "
        if children:
            first = lines[min(children) - 1]
            indent = first[: len(first) - len(first.lstrip())]
        lines.insert(section, f"{indent}{key}: {rendered}")
        where = _line_map("\n".join(lines) + "\n")
    out = "\n".join(lines) + "\n"
    robot_from_mapping(yaml.safe_load(out), source, _line_map(out))  # still a valid file
    return out
