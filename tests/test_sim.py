"""The simulator's physics and reproducibility."""

from __future__ import annotations

import re

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import simulated

from slipcli.cli import cli
from slipcli.errors import ConfigError
from slipcli.pipeline import SimulateOptions, simulate_columns
from slipcli.robot import Plant
from slipcli.sim.plant import GRAVITY_MPS2, PROGRESS_EVERY, TERRAINS


def _wheel_speed(cols, side):
    return np.gradient(cols[f"enc_{side}"], cols["t"]) * Plant().r_over_g_m


def test_no_slip_terrain_wheel_speed_equals_body_speed():
    cols = simulated(scenario="paper", terrain="concrete", fdr_amplitude_n=0.0)
    cruise = (cols["t"] > 3.0) & (cols["t"] < 5.5)  # steady 0.1 m/s
    v_w = _wheel_speed(cols, "l")[cruise]
    assert np.mean(cols["gt_v"][cruise]) > 0.09
    assert np.max(np.abs(v_w - cols["gt_v"][cruise])) < 0.005 * 0.1 + 0.004  # quantisation
    assert np.max(np.abs(cols["gt_slip_l"][cruise])) < 0.005


def test_heavy_slip_terrain_slips():
    cols = simulated(scenario="paper", seed=1)
    sudden = (cols["t"] > 6.0) & (cols["t"] < 6.3)
    braking = (cols["t"] > 11.0) & (cols["t"] < 11.2)
    assert np.max(cols["gt_slip_l"][sudden]) > 0.4  # big slip when accelerating
    assert np.min(cols["gt_slip_l"][braking]) < -0.3  # negative slip when braking
    cruise = (cols["t"] > 3.0) & (cols["t"] < 5.5)
    assert 0.05 < np.mean(cols["gt_slip_l"][cruise]) < 0.3


def test_momentum_balance():
    """M dV/dt = sum F_x - F_dr, with F_x = mu(lambda) N rebuilt from the truth columns."""
    cols = simulated(scenario="paper", fdr_amplitude_n=0.0)
    plant, terrain = Plant(), TERRAINS["alumina"]
    normal = plant.mass_kg * GRAVITY_MPS2 * (2 / 3) / 2
    moving = (cols["t"] > 2.5) & (cols["t"] < 10.5)
    force = sum(
        normal * terrain.mu_max * np.tanh(cols[f"gt_slip_{s}"] / terrain.lambda_c) for s in "lr"
    )
    net = force - cols["gt_fdr"]
    t = cols["t"]
    impulse = np.sum(0.5 * (net[1:] + net[:-1]) * np.diff(t) * moving[1:])
    dv = cols["gt_v"][moving][-1] - cols["gt_v"][moving][0]
    assert abs(plant.mass_kg * dv - impulse) < 0.02 * abs(impulse) + 0.05


def test_position_is_integral_of_velocity():
    cols = simulated(scenario="stop_and_go", seed=2)
    x = np.concatenate(([0.0], np.cumsum(0.5 * (cols["gt_v"][1:] + cols["gt_v"][:-1]) * 1e-3)))
    assert np.max(np.abs(x - cols["gt_x"])) < 1e-3
    assert cols["gt_v"].min() < -0.1  # the reverse leg


def test_encoder_is_quantised_to_14_bits():
    cols = simulated(scenario="paper")
    quantum = 2 * np.pi / 2**14
    steps = np.round(cols["enc_l"] / quantum)
    assert np.max(np.abs(steps * quantum - cols["enc_l"])) < 1e-8


def test_vo_rate_noise_and_dropouts():
    cols = simulated(scenario="stop_and_go", seed=2, vo_dropout=0.3, vo_noise_m=0.01)
    rows = np.isfinite(cols["vo_x"])
    assert rows[0] and cols["vo_x"][0] == 0.0  # VO's frame is its first pose
    expected = int(cols["t"][-1]) + 1
    assert 0.5 * expected < rows.sum() < 0.9 * expected
    noise = cols["vo_x"][rows][1:] - cols["gt_x"][rows][1:]
    assert 0.005 < np.std(noise) < 0.02


def test_same_seed_same_log_other_seed_other_noise():
    a = simulated(scenario="paper", seed=7)
    b = simulated(scenario="paper", seed=7)
    c = simulated(scenario="paper", seed=8)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    rows = np.isfinite(a["vo_x"])
    assert not np.array_equal(a["vo_x"][rows], c["vo_x"][rows])


def test_torque_limit_holds():
    cols = simulated(scenario="paper")
    assert np.max(np.abs(cols["torque_l"])) <= 0.3 + 1e-12


# --- option validation (#16 item 9) ------------------------------------------------------


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"scenario": "long", "duration_s": float("nan")}, r"--duration must be between 15 and"),
        ({"scenario": "long", "duration_s": 1e9}, r"--duration must be between 15 and 3600 s"),
        ({"scenario": "long", "duration_s": 10.0}, r"--duration .* got 10$"),
        ({"duration_s": 60.0}, r"--duration applies to --scenario long only \(paper has"),
        ({"seed": -1}, r"--seed must be between 0 and 4294967295, got -1"),
        ({"seed": 2**40}, r"--seed must be between 0 and"),
        ({"seed": 1.5}, r"--seed must be a whole number, got 1.5"),
        ({"vo_rate_hz": 1e12}, r"--vo-rate must be between 0 and 1000 Hz, got 1e\+12"),
        ({"vo_rate_hz": float("nan")}, r"--vo-rate must be between 0 and 1000 Hz, got nan"),
        ({"vo_rate_hz": 1e-9}, r"--vo-rate must be 0 \(no VO\) or at least 0.001 Hz"),
        ({"vo_rate_hz": -1.0}, r"--vo-rate must be between 0 and"),
        ({"vo_noise_m": float("inf")}, r"--vo-noise must be between 0 and 10 m, got inf"),
        ({"fdr_n": -1.0}, r"--fdr must be between 0 and 10000 N, got -1"),
        ({"fdr_n": float("nan")}, r"--fdr must be between 0 and 10000 N, got nan"),
        ({"fdr_amplitude_n": -0.1}, r"--fdr-amplitude must be between 0 and"),
        ({"fdr_n": 0.2}, r"--fdr-amplitude 0.5 N is larger than --fdr 0.2 N"),
        ({"fdr_speed_coeff_ns_per_m": 1e6}, r"--fdr-speed-coeff must be between 0 and 10000"),
        ({"vo_dropout": 1.0}, r"--vo-dropout must be in \[0, 1\), got 1"),
        ({"vo_dropout": float("nan")}, r"--vo-dropout must be in \[0, 1\)"),
        ({"scenario": "fast"}, r"--scenario 'fast' is not one of: paper, stop_and_go, long"),
        ({"terrain": "ice"}, r"--terrain 'ice' is not one of: alumina, concrete"),
    ],
)
def test_bad_simulate_options(options, message):
    with pytest.raises(ConfigError, match=message):
        SimulateOptions(**options).check()


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"scenario": "long", "duration_s": 15.0},
        {"scenario": "long", "duration_s": 3600.0},
        {"seed": 2**32 - 1, "vo_rate_hz": 1000.0, "fdr_n": 0.0, "fdr_amplitude_n": 0.0},
        {"vo_rate_hz": 0.0},
        {"seed": np.int64(3)},
    ],
)
def test_simulate_options_at_the_ends_of_their_ranges_pass(options):
    SimulateOptions(**options).check()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenario", "long", "--duration", "nan"], r"--duration must be between 15 and 3600"),
        (["--seed", "-1"], r"--seed must be between 0 and 4294967295, got -1"),
        (["--vo-rate", "1e12"], r"--vo-rate must be between 0 and 1000 Hz"),
        (["--scenario", "long", "--duration", "1e9"], r"--duration must be between 15 and 3600"),
    ],
)
def test_simulate_cli_refuses_bad_options_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "x.csv"
    result = CliRunner().invoke(cli, ["simulate", str(out), *args])
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1
    assert re.search(message, result.output) and "Traceback" not in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_highest_vo_rate_gives_a_pose_every_sample():
    cols = simulated(scenario="paper", vo_rate_hz=1000.0)
    assert np.isfinite(cols["vo_x"]).all()


# --- progress (#17 item 7) ---------------------------------------------------------------


def test_progress_reports_every_few_thousand_samples_and_the_end():
    calls = []
    cols = simulate_columns(
        SimulateOptions(scenario="paper"), progress=lambda d, n: calls.append((d, n))
    )
    total = cols["t"].size
    assert calls[0] == (0, total) and calls[-1] == (total, total)
    done = [d for d, _ in calls]
    assert done == sorted(done) and len(calls) == -(-total // PROGRESS_EVERY) + 1


def test_cli_shows_a_bar_only_on_a_terminal_for_long_runs(monkeypatch):
    from slipcli.cli import main_simulate as cli_module

    shown = []

    class Bar:
        pos = 0

        def __init__(self, length, **kwargs):
            shown.append(length)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            shown.append("closed")

        def update(self, n):
            self.pos += n

    monkeypatch.setattr(cli_module.click, "progressbar", Bar)
    monkeypatch.setattr(cli_module.sys.stderr, "isatty", lambda: True, raising=False)
    with cli_module._sim_progress() as progress:
        progress(0, 14_001)  # the paper scenario: too short for a bar
    assert shown == []
    with cli_module._sim_progress() as progress:
        for done in (0, 5000, 300_001):
            progress(done, 300_001)
    assert shown == [300_001, "closed"]
    monkeypatch.setattr(cli_module.sys.stderr, "isatty", lambda: False, raising=False)
    with cli_module._sim_progress() as progress:
        assert progress is None


def test_cli_names_are_the_simulators():
    """The CLI lists scenario and terrain names from sim/names.py without loading numpy."""
    from slipcli.sim import names, scenarios

    assert set(names.TERRAINS) == set(TERRAINS)
    for name in names.SCENARIOS:
        assert scenarios.scenario(name, 0, 20.0).duration_s > 0
