"""Robot file: round trip through `robot show`, and one test per validation error."""

from __future__ import annotations

import dataclasses

import pytest

from slipcli.errors import ConfigError
from slipcli.robot import Robot, load_robot, render_robot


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
        ("log:\n  torque_input: current\n", r"log.torque_constant_nm_per_a: must be > 0 when"),
        ("log:\n  encoder_input: counts\n", r"log.counts_per_rev: must be > 0 when"),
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
