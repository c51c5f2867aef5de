"""Robot file: round trip through `robot show`, and one test per validation error."""

from __future__ import annotations

import dataclasses
import time

import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from slipcli.cli import cli
from slipcli.errors import ConfigError
from slipcli.robot import (
    _SCHEMA,
    Robot,
    RobotFileError,
    _coerce,
    _Key,
    load_robot,
    render_robot,
    set_plant_values,
    with_overrides,
)


def _write(tmp_path, text: str):
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    return path


def _same(a: Robot, b: Robot) -> bool:
    return dataclasses.replace(a, source="") == dataclasses.replace(b, source="")


def test_builtin_is_paper_table_1():
    p = load_robot(None).plant
    assert (p.inertia_kgm2, p.viscous_nms_per_rad, p.coulomb_nm) == (4.8e-6, 6.3e-5, 2.3e-2)
    assert (p.wheel_radius_m, p.gear_ratio, p.mass_kg) == (0.05, 31.0, 30.6)


def test_show_round_trips(tmp_path):
    path = _write(tmp_path, render_robot(Robot()))
    assert _same(load_robot(path), Robot())


def test_round_trip_keeps_user_values(tmp_path):
    path = _write(tmp_path, "robot:\n  mass_kg: 12.5\nlog:\n  encoder_side: wheel\n")
    loaded = load_robot(path)
    again = load_robot(_write(tmp_path, render_robot(loaded)))
    assert again.plant.mass_kg == 12.5 and again.log.encoder_side == "wheel"
    assert _same(loaded, again)


def test_partial_file_fills_defaults(tmp_path):
    loaded = load_robot(_write(tmp_path, "robot:\n  driving_resistance_n: 12\n"))
    assert loaded.plant.driving_resistance_n == 12.0
    assert loaded.plant.mass_kg == 30.6


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "robot:\n  mass_kgg: 3\n",
            r"robot.yaml:2: robot.mass_kgg: unknown key; did you mean 'mass_kg'",
        ),
        ("robott:\n  mass_kg: 3\n", r"robot.yaml:1: robott: unknown section; did you mean 'robot'"),
        ("robot:\n  mass_kg: heavy\n", r":2: robot.mass_kg: expected a number, got str 'heavy'"),
        ("robot:\n  mass_kg: true\n", r"robot.mass_kg: expected a number, got bool"),
        ("robot:\n  mass_kg: 0\n", r":2: robot.mass_kg: must be > 0, got 0"),
        ("robot:\n  wheel_radius_m: -0.05\n", r"robot.wheel_radius_m: must be > 0, got -0.05"),
        ("robot:\n  gear_ratio: 0\n", r"robot.gear_ratio: must be > 0"),
        ("robot:\n  coulomb_nm: -1\n", r"robot.coulomb_nm: must be >= 0"),
        ("estimator:\n  gamma_1: 0.6\n", r"gamma_1 \+ gamma_2 must be 1 .* got 0.6 \+ 0.5 = 1.1"),
        (
            "estimator:\n  gamma_1: 1.5\n  gamma_2: -0.5\n",
            r"estimator.gamma_1: must be between 0 and 1",
        ),
        (
            "estimator:\n  start: sometime\n",
            r"estimator.start: 'sometime' is not one of: auto, rest",
        ),
        (
            "estimator:\n  sample_time_s: 0.01\n  filter_tau_s: 0.01\n",
            r"too coarse for filter_tau_s",
        ),
        (
            "log:\n  torque_input: current\n",
            r"robot.yaml:2: log.torque_input: torque_constant_nm_per_a must be > 0 when",
        ),
        (
            "log:\n  encoder_input: counts\n",
            r"robot.yaml:2: log.encoder_input: counts_per_rev must be > 0 when",
        ),
        ("log:\n  time: 3\n", r"log.time: expected text, got int"),
        ("robot: [1, 2]\n", r"robot: expected a mapping of keys"),
        ("- 1\n- 2\n", r"expected a mapping of sections"),
        ("robot:\n  mass_kg: [1\n", r"robot.yaml:3: YAML syntax error"),
    ],
)
def test_validation_errors(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_robot(_write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="robot file not found"):
        load_robot(tmp_path / "nope.yaml")


def test_directory(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_robot(tmp_path)


def test_errors_are_value_errors_too(tmp_path):
    with pytest.raises(ValueError):
        load_robot(_write(tmp_path, "robot:\n  mass_kg: 0\n"))


# --- physical ranges (#16 item 9) --------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "robot:\n  mass_kg: 1e308\n",
            r"robot.yaml:2: robot.mass_kg: 1e\+308 is outside the physical range 0.01 .. 100000$",
        ),
        (
            "robot:\n  wheel_radius_m: 1e300\n",
            r":2: robot.wheel_radius_m: 1e\+300 is outside the physical range 0.001 .. 5$",
        ),
        ("robot:\n  gear_ratio: 20000\n", r"robot.gear_ratio: 20000 is outside .* 0.01 .. 10000"),
        (
            "robot:\n  inertia_kgm2: 1e-12\n",
            r"robot.inertia_kgm2: 1e-12 is outside .* 1e-09 .. 100",
        ),
        ("robot:\n  coulomb_nm: 2e4\n", r"robot.coulomb_nm: 20000 is outside .* 0 .. 10000"),
        ("robot:\n  driving_resistance_n: 2e6\n", r"robot.driving_resistance_n: 2e\+06 is outside"),
        (
            "estimator:\n  sample_time_s: 1e-9\n",
            r":2: estimator.sample_time_s: 1e-09 is outside the physical range 1e-05 .. 1$",
        ),
        ("estimator:\n  filter_tau_s: 100\n", r"estimator.filter_tau_s: 100 is outside"),
        ("estimator:\n  epsilon_mps: 5\n", r"estimator.epsilon_mps: 5 is outside .* 1e-06 .. 1"),
        ("estimator:\n  max_gap_s: 1e5\n", r"estimator.max_gap_s: 100000 is outside .* 3600"),
        ("log:\n  counts_per_rev: 1e12\n", r"log.counts_per_rev: 1e\+12 is outside .* 0 .. 1e\+09"),
        ("mcap:\n  truth_wheel_radius_m: 50\n", r"mcap.truth_wheel_radius_m: 50 is outside"),
        ("robot:\n  mass_kg: .inf\n", r"robot.mass_kg: expected a finite number, got inf"),
        ("robot:\n  mass_kg: .nan\n", r"robot.mass_kg: expected a finite number, got nan"),
    ],
)
def test_values_out_of_physical_range(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_robot(_write(tmp_path, text))


def test_range_ends_are_allowed(tmp_path):
    low = load_robot(_write(tmp_path, "robot:\n  mass_kg: 0.01\n  wheel_radius_m: 5\n"))
    assert (low.plant.mass_kg, low.plant.wheel_radius_m) == (0.01, 5.0)
    with pytest.raises(ConfigError, match="outside"):
        load_robot(_write(tmp_path, "robot:\n  mass_kg: 0.00999\n"))


def test_every_number_key_has_a_range_shown_by_robot_show():
    """A new number key needs low/high in its _Key: the range is checked and documented."""
    shown = render_robot(Robot())
    for section, (attr, keys) in _SCHEMA.items():
        for key, spec in keys.items():
            if isinstance(getattr(getattr(Robot(), attr), key), float):
                assert spec.low is not None and spec.high is not None, f"{section}.{key}"
                assert spec.low <= getattr(getattr(Robot(), attr), key) <= spec.high
                line = next(ln for ln in shown.splitlines() if ln.startswith(f"  {key}:"))
                assert line.endswith(f"; range {spec.range_text()}"), line


def test_number_key_without_range_is_still_bounded():
    key = _Key("x [m]")
    assert _coerce(1e11, 0.0, key, "f: x") == 1e11
    with pytest.raises(ConfigError, match=r"f: x: 1e\+13 is outside the physical range"):
        _coerce(1e13, 0.0, key, "f: x")


# --- YAML (#16 item 4 and 9) --------------------------------------------------------------


def test_exponent_without_dot_is_a_number(tmp_path):
    loaded = load_robot(
        _write(
            tmp_path,
            "robot:\n  inertia_kgm2: 5e-6\n  mass_kg: 3E1\nestimator:\n"
            "  sample_time_s: 1e-3\n  filter_tau_s: +2.0e-2\n",
        )
    )
    assert loaded.plant.inertia_kgm2 == 5e-6 and loaded.plant.mass_kg == 30.0
    assert loaded.estimator.sample_time_s == 1e-3 and loaded.estimator.filter_tau_s == 0.02
    assert load_robot(_write(tmp_path, "name: 1e3x\n")).name == "1e3x"  # text stays text


def test_alias_bomb_is_refused_at_once(tmp_path):
    rows = ["a: &a [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 9):
        rows.append(f"{chr(97 + i)}: &{chr(97 + i)} [" + ", ".join([f"*{chr(96 + i)}"] * 9) + "]")
    path = _write(tmp_path, "\n".join(rows) + "\n")
    started = time.perf_counter()
    with pytest.raises(
        ConfigError, match=r"robot.yaml:1: anchors and aliases \(& and \*\) are not allowed"
    ):
        load_robot(path)
    assert time.perf_counter() - started < 0.5  # 9^9 elements if expanded


def test_alias_alone_is_refused(tmp_path):
    text = "robot:\n  mass_kg: &m 3\n  inertia_kgm2: *m\n"
    with pytest.raises(ConfigError, match=r"robot.yaml:2: anchors and aliases"):
        load_robot(_write(tmp_path, text))


def test_key_given_twice(tmp_path):
    with pytest.raises(
        ConfigError, match=r"robot.yaml:3: robot.mass_kg: given twice \(first on line 2\)"
    ):
        load_robot(_write(tmp_path, "robot:\n  mass_kg: 3\n  mass_kg: 4\n"))


def test_huge_file_is_refused_unread(tmp_path):
    path = _write(tmp_path, "# " + "x" * 1_000_001 + "\n")
    with pytest.raises(ConfigError, match=r"robot.yaml: too big for a robot file \(over 1000000"):
        load_robot(path)


@pytest.mark.parametrize(
    ("fdr_n", "message"),
    [
        (float("inf"), r"--fdr must be at most 1e\+06 N, got inf"),
        (2e6, r"--fdr must be at most 1e\+06 N, got 2e\+06"),
        (float("nan"), r"--fdr must be >= 0 N, got nan"),
    ],
)
def test_fdr_override_has_the_robot_file_range(fdr_n, message):
    with pytest.raises(ConfigError, match=message):
        with_overrides(Robot(), driving_resistance_n=fdr_n)
    assert with_overrides(Robot(), driving_resistance_n=1e6).plant.driving_resistance_n == 1e6


def test_deep_nesting_is_refused(tmp_path):
    path = _write(tmp_path, "robot: " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError, match=r"robot.yaml:1: nested deeper than 20 levels"):
        load_robot(path)


def test_number_with_too_many_digits(tmp_path):
    path = _write(tmp_path, "robot:\n  mass_kg: 1" + "0" * 5000 + "\n")
    with pytest.raises(ConfigError, match=r"a value cannot be read: a number has too many digits$"):
        load_robot(path)


def test_endless_device_is_read_only_up_to_the_limit():
    with pytest.raises(ConfigError, match=r"/dev/zero: too big for a robot file"):
        load_robot("/dev/zero")


def test_terminal_escapes_in_names_are_shown_escaped(tmp_path):
    path = tmp_path / "r\x1b[31m.yaml"
    path.write_text('robot:\n  "mass\\e[2J": 3\n')
    with pytest.raises(ConfigError) as info:
        load_robot(path)
    assert "\x1b" not in str(info.value)
    assert str(info.value).startswith(f"{tmp_path}/r\\x1b[31m.yaml:2: robot.mass\\x1b[2J: unknown")
    with pytest.raises(ConfigError, match=r"/gone\\x1b\[31m.yaml: robot file not found$"):
        load_robot(tmp_path / "gone\x1b[31m.yaml")


def test_unreadable_file(tmp_path):
    path = _write(tmp_path, "name: x\n")
    path.chmod(0)
    try:
        path.read_text()
    except PermissionError:
        with pytest.raises(
            ConfigError, match=r"robot.yaml: cannot read robot file: Permission denied$"
        ):
            load_robot(path)
    else:
        pytest.skip("running as a user who can read any file")


# --- columns and joints ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "log:\n  encoder_left: torque_l\n",
            r"robot.yaml:2: log.encoder_left: column 'torque_l' is already mapped to"
            r" log.torque_left; each input needs its own column",
        ),
        (
            "log:\n  truth_v: t\n",
            r":2: log.truth_v: column 't' is already mapped to log.time",
        ),
        ("log:\n  time: ''\n", r":2: log.time: must name a column \(it is required\)"),
        (
            "mcap:\n  right_joint: left_wheel_joint\n",
            r":2: mcap.right_joint: 'left_wheel_joint' is also mcap.left_joint",
        ),
        (
            "mcap:\n  truth_joint: right_wheel_joint\n",
            r":2: mcap.truth_joint: 'right_wheel_joint' is a driven wheel",
        ),
    ],
)
def test_mapping_conflicts(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_robot(_write(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "estimator:\n  gamma_1: 0.6\n",
            r"robot.yaml:2: estimator.gamma_1: gamma_1 \+ gamma_2 must be 1",
        ),
        (
            "estimator:\n  gamma_1: 0.6\n  gamma_2: 0.6\n",
            r"robot.yaml:3: estimator.gamma_2: gamma_1 \+ gamma_2 must be 1",
        ),
        (
            "estimator:\n  sample_time_s: 0.01\n  filter_tau_s: 0.01\n",
            r"robot.yaml:2: estimator.sample_time_s: sample_time_s = 0.01 s is too coarse",
        ),
        (
            "log:\n  torque_left: vo_x\n",
            r"robot.yaml:2: log.torque_left: column 'vo_x' is already mapped to log.vo_x;",
        ),
        (
            "mcap:\n  left_joint: right_wheel_joint\n",
            r"robot.yaml:2: mcap.left_joint: 'right_wheel_joint' is also mcap.right_joint;",
        ),
    ],
)
def test_a_problem_between_keys_names_the_line_of_the_key_the_file_sets(tmp_path, text, message):
    """The other key of the pair is a default (no line): the message is placed at the one
    the user wrote, as a one-key problem is."""
    with pytest.raises(ConfigError, match=message):
        load_robot(_write(tmp_path, text))


def test_empty_optional_columns_do_not_clash(tmp_path):
    loaded = load_robot(_write(tmp_path, "log:\n  truth_x: ''\n  truth_v: ''\n  vo_x: ''\n"))
    assert loaded.log.truth_x == loaded.log.truth_v == ""


# --- all problems at once (#17 item 7) ---------------------------------------------------

THREE_PROBLEMS = "robot:\n  mass_kg: 0\n  wheel_radius_m: 1e300\nlog:\n  encoder_left: torque_l\n"


def test_load_collects_every_problem(tmp_path):
    with pytest.raises(RobotFileError) as info:
        load_robot(_write(tmp_path, THREE_PROBLEMS))
    assert [p.split(": ")[1] for p in info.value.problems] == [
        "robot.mass_kg",
        "robot.wheel_radius_m",
        "log.encoder_left",
    ]
    assert [p.split(":")[1] for p in info.value.problems] == ["2", "3", "5"]
    assert str(info.value).endswith(
        "(and 2 more; `slipcli robot check " + str(tmp_path / "robot.yaml") + "` lists all)"
    )
    assert "\n" not in str(info.value)


def test_robot_check_prints_every_problem(tmp_path):
    path = _write(tmp_path, THREE_PROBLEMS + "robott: {}\n")
    result = CliRunner().invoke(cli, ["robot", "check", str(path)])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 4 and all(line.startswith(f"Error: {path}:") for line in lines)
    assert "robot.mass_kg: must be > 0" in lines[0] and "unknown section" in lines[3]
    assert "Traceback" not in result.output


def test_robot_check_ok(tmp_path):
    result = CliRunner().invoke(cli, ["robot", "check", str(_write(tmp_path, "name: mine\n"))])
    assert result.exit_code == 0 and result.output.strip().endswith("OK (mine)")


# --- tune-fdr --write (#17 item 7) -------------------------------------------------------


def test_written_values_are_rounded_and_a_new_key_is_documented():
    text = "name: x\nrobot:\n  mass_kg: 30.6  # mine\n"
    out = set_plant_values(
        text, {"mass_kg": 30.600000000000001, "driving_resistance_n": 16.014315204994972}
    )
    assert "  mass_kg: 30.6  # mine" in out.splitlines()
    assert (
        "  driving_resistance_n: 16.0143  # F_dr, mean driving resistance [N]; range 0 .. 1e+06"
        in out.splitlines()
    )
    again = set_plant_values(out, {"driving_resistance_n": 15.98765432})
    assert "  driving_resistance_n: 15.9877  # F_dr, mean driving resistance" in again


def test_written_value_without_robot_section(tmp_path):
    out = set_plant_values("name: x\n", {"driving_resistance_n": 0.000123456789})
    assert out.endswith(
        "robot:\n  driving_resistance_n: 0.000123457  # F_dr, mean driving resistance [N];"
        " range 0 .. 1e+06\n"
    )
    assert load_robot(_write(tmp_path, out)).plant.driving_resistance_n == 0.000123457


# --- the sample robot file ---------------------------------------------------------------


def test_sample_robot_file_is_robot_show_output():
    """Regenerate with: slipcli robot show --robot sample_logs/robot.yaml > new && mv new ..."""
    path = SAMPLE_LOGS / "robot.yaml"
    assert path.read_text() == render_robot(load_robot(path))
    assert "mcap:" in path.read_text()
