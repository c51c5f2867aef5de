"""Real robot logs (#14): auto rates, held values, drive layouts, torque inputs, IMU, info.

Fixtures in tests/data/real/ are excerpts of the BorealTC Husky and FrictionMaps DS5 data
sets (MIT, licences beside them; make_fixtures.py says how they were cut).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import SAMPLE_LOGS, simulated

from slipcli.errors import ConfigError, LogFormatError
from slipcli.estimation.run import Method, estimate
from slipcli.logs import open_log
from slipcli.logs.align import align, choose_rates
from slipcli.logs.convert import direction, log_from_columns, motor_torque_nm, update_rows
from slipcli.logs.info import format_info, log_info
from slipcli.pipeline import run_estimate
from slipcli.robot import EstimatorSettings, LogMapping, Robot, load_robot

REAL = Path(__file__).resolve().parent / "data" / "real"
HUSKY = REAL / "husky_asphalt.csv"
DS5 = REAL / "ds5_core.csv"


@pytest.fixture(scope="module")
def husky_robot() -> Robot:
    return load_robot(REAL / "robot_husky.yaml")


@pytest.fixture(scope="module")
def ds5_robot() -> Robot:
    return load_robot(REAL / "robot_ds5_single.yaml")


def _with_log(robot: Robot, **changes) -> Robot:
    return dataclasses.replace(robot, log=dataclasses.replace(robot.log, **changes))


def _with_estimator(robot: Robot, **changes) -> Robot:
    return dataclasses.replace(robot, estimator=dataclasses.replace(robot.estimator, **changes))


def _write(tmp_path: Path, frame: pd.DataFrame, name: str = "log.csv") -> Path:
    path = tmp_path / name
    frame.to_csv(path, index=False)
    return path


# --- rates ------------------------------------------------------------------------------


def test_auto_rates_at_1_khz_are_the_papers():
    rates = choose_rates(1e-3, Robot())
    assert (rates.sample_time_s, rates.filter_tau_s, rates.max_gap_s) == (1e-3, 1e-2, 0.1)


def test_auto_rates_give_todays_result_on_paper_csv():
    explicit = _with_estimator(Robot(), sample_time_s=1e-3, filter_tau_s=1e-2, max_gap_s=0.1)
    auto = align(open_log(SAMPLE_LOGS / "paper.csv", Robot()), Robot())
    fixed = align(open_log(SAMPLE_LOGS / "paper.csv", explicit), explicit)
    assert auto.dt_s == 1e-3 and auto.filter_tau_s == 1e-2
    assert not any("auto estimator settings" in w for w in auto.warnings)
    a, b = estimate(auto, Robot(), Method.B), estimate(fixed, explicit, Method.B)
    np.testing.assert_array_equal(a.x_m, b.x_m)


def test_auto_rates_follow_a_6_5_hz_log(husky_robot):
    aligned = align(open_log(HUSKY, husky_robot), husky_robot)
    period = 1 / 6.5
    assert aligned.filter_tau_s == pytest.approx(3 * period, rel=1e-6)
    assert aligned.dt_s == pytest.approx(0.3 * period, rel=1e-6)
    assert aligned.rates["max_gap_s"] == pytest.approx(5 * period, rel=1e-6)
    assert aligned.rates["auto"] == ["sample_time_s", "filter_tau_s", "max_gap_s"]
    note = [w for w in aligned.warnings if "auto estimator settings" in w]
    assert note and "filter_tau_s = 0.462 s" in note[0] and "6.5 Hz" in note[0]


def test_explicit_sample_time_keeps_tau_at_least_two_steps():
    robot = _with_estimator(Robot(), sample_time_s=0.02)
    rates = choose_rates(1e-3, robot)
    assert rates.filter_tau_s == 0.04 and rates.sample_time_s == 0.02


def test_too_low_rate_names_the_key_and_a_value_that_works(husky_robot):
    robot = _with_estimator(husky_robot, filter_tau_s=0.1, sample_time_s=0.01)
    with pytest.raises(
        LogFormatError,
        match=r"6.5 Hz is too low .* set estimator.filter_tau_s to auto or to at"
        r" least 0.33 s",
    ):
        align(open_log(HUSKY, robot), robot)
    fixed = _with_estimator(husky_robot, filter_tau_s=0.33, sample_time_s=0.033)
    assert align(open_log(HUSKY, fixed), fixed).filter_tau_s == 0.33


def test_auto_refuses_a_log_slower_than_2_hz(tmp_path):
    t = np.arange(0, 60.0, 1.0)  # 1 Hz, in seconds as declared: no wheel logger is this slow
    frame = pd.DataFrame({"t": t, "torque_l": 0.0, "torque_r": 0.0, "enc_l": t, "enc_r": t})
    path = _write(tmp_path, frame)
    with pytest.raises(
        LogFormatError,
        match=r"sample rate 1 Hz is too low .*below 2 Hz no filter_tau_s is picked automatically:"
        r" set estimator.filter_tau_s to at least 2.\d s",
    ):
        align(open_log(path, Robot()), Robot())
    forced = _with_estimator(Robot(), filter_tau_s=2.2)
    assert align(open_log(path, forced), forced).dt_s == pytest.approx(0.22)


def test_gap_names_the_key_and_a_value_that_works(tmp_path, husky_robot):
    frame = pd.read_csv(HUSKY)
    gappy = pd.concat([frame.iloc[:100], frame.iloc[110:]])  # 1.69 s without rows
    path = _write(tmp_path, gappy)
    with pytest.raises(
        LogFormatError,
        match=r"gap of 1.69 s .* estimator.max_gap_s = 0.769 s.* set estimator.max_gap_s to 1.8",
    ):
        align(open_log(path, husky_robot), husky_robot)
    fixed = _with_estimator(husky_robot, max_gap_s=1.8)
    assert align(open_log(path, fixed), fixed).n > 0


# --- held values ------------------------------------------------------------------------


def _held_log(rows_hz: float = 20.0, update_hz: float = 1.0, seconds: float = 10.0):
    """A wheel turning at 2 rad/s (motor side) with torque 0.1 N m + a 1 Hz sine, both read by
    a logger at `rows_hz` that carries each value until the source's next update."""
    t = np.arange(0, seconds, 1 / rows_hz)
    fresh = np.floor(t * update_hz + 1e-9) / update_hz  # time of the last update
    return t, 2.0 * fresh, 0.1 + 0.05 * np.sin(2 * np.pi * fresh)


def test_held_signal_is_found_and_its_update_rate_reported():
    t, angle, torque = _held_log()
    rows, per_update = update_rows(angle)
    assert per_update == 20 and rows.size == 11  # 10 updates + the last row
    columns = {"t": t, "torque_l": torque, "torque_r": torque, "enc_l": angle, "enc_r": angle}
    log = log_from_columns("held", Robot(), columns)
    assert log.signals["enc_l"]["held"] and log.signals["torque_l"]["held"]
    assert log.signals["enc_l"]["update_hz"] == pytest.approx(1.0)
    assert log.signals["enc_l"]["rows_hz"] == pytest.approx(20.0)
    aligned = align(log, Robot())
    assert any("'enc_l' holds its value" in w and "updated at 1 Hz" in w for w in aligned.warnings)


def test_held_angle_is_interpolated_between_real_updates():
    t, angle, _ = _held_log()
    columns = {"t": t, "torque_l": t * 0, "torque_r": t * 0, "enc_l": angle, "enc_r": angle}
    log = log_from_columns("held", Robot(), columns)
    truth = 2.0 * t  # the wheel really turns at 2 rad/s; each update is measured on time
    inside = t <= 9.0  # after the last update the log cannot tell
    np.testing.assert_allclose(log.angle_l_rad[inside], truth[inside], atol=1e-9)
    assert np.max(np.abs(angle[inside] - truth[inside])) > 1.8  # the rows: a staircase


def test_long_run_of_a_held_signal_is_a_real_stop():
    raw = np.repeat([0.0, 1.0, 2.0, 2.0, 2.0, 2.0, 3.0, 4.0], 5)  # updates every 5 rows
    rows, per_update = update_rows(raw)
    assert per_update == 5
    # the 20-row run of 2.0: an update at its start and 5 rows before its end
    np.testing.assert_array_equal(rows, [0, 5, 10, 25, 30, 35, 39])


def test_husky_wheel_speeds_are_quantized_not_held(husky_robot):
    log = open_log(HUSKY, husky_robot)
    vel = log.signals["velL"]
    assert not vel["held"] and vel["update_hz"] == pytest.approx(6.5, rel=1e-6)
    assert vel["changes_hz"] == pytest.approx(0.489, abs=0.001)  # plateaus of a 1/127 m/s step


# --- drive layouts ----------------------------------------------------------------------


def test_four_wheel_columns_are_summed_and_averaged():
    cols = simulated(scenario="paper", seed=3)
    robot = _with_log(
        Robot(),
        torque_left=("tfl", "trl"),
        torque_right=("tfr", "trr"),
        encoder_left=("efl", "erl"),
        encoder_right=("efr", "err"),
    )
    four = dict(cols)
    wobble = 0.01 * np.sin(cols["t"])
    four.update(tfl=0.3 * cols["torque_l"], trl=0.7 * cols["torque_l"])
    four.update(tfr=0.6 * cols["torque_r"], trr=0.4 * cols["torque_r"])
    four.update(efl=cols["enc_l"] + wobble, erl=cols["enc_l"] - wobble)
    four.update(efr=cols["enc_r"] - wobble, err=cols["enc_r"] + wobble)
    two = log_from_columns("two", Robot(), cols)
    log = log_from_columns("four", robot, four)
    np.testing.assert_allclose(log.torque_l_nm, two.torque_l_nm, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(log.torque_r_nm, two.torque_r_nm, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(log.angle_l_rad, two.angle_l_rad, atol=1e-12)
    np.testing.assert_allclose(log.angle_r_rad, two.angle_r_rad, atol=1e-12)


def test_single_motor_is_split_over_the_two_sides(ds5_robot):
    """The DS5 raw stream as drive: single equals the user's own split (cM/2 per side)."""
    frame = pd.read_csv(DS5)
    single = log_from_columns("ds5", ds5_robot, {c: frame[c].to_numpy() for c in frame})
    sides = _with_log(
        ds5_robot,
        drive="sides",
        torque_left="half",
        torque_right="half",
        encoder_left="v_mps",
        encoder_right="v_mps",
    )
    columns = {c: frame[c].to_numpy() for c in frame} | {"half": frame["cM"].to_numpy() / 2}
    split = log_from_columns("ds5", sides, columns)
    np.testing.assert_allclose(single.torque_l_nm, split.torque_l_nm, rtol=1e-15)
    np.testing.assert_array_equal(single.torque_r_nm, single.torque_l_nm)
    np.testing.assert_array_equal(single.angle_l_rad, split.angle_l_rad)
    np.testing.assert_array_equal(single.angle_r_rad, single.angle_l_rad)
    assert single.torque_l_nm[0] == pytest.approx(0.0543 * 2.75 / 2)


def test_missing_column_of_a_list_is_named(tmp_path):
    cols = simulated(scenario="paper", seed=3)
    path = _write(tmp_path, pd.DataFrame({k: cols[k] for k in ("t", "torque_l", "enc_l", "enc_r")}))
    robot = _with_log(Robot(), torque_left=("torque_l", "torque_rl"), torque_right="torque_l")
    with pytest.raises(
        LogFormatError, match=r"missing required column\(s\) torque_rl; columns are"
    ):
        open_log(path, robot)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("log:\n  torque_left: [a, 3]\n", r"log.torque_left: expected a column name or a list"),
        ("log:\n  encoder_right: []\n", r"log.encoder_right: expected a column name or a list"),
        ("log:\n  drive: tank\n", r"log.drive: 'tank' is not one of: sides, single"),
        ("log:\n  torque_input: power\n", r":2: log.torque_input: log.voltage must name a column"),
        ("log:\n  torque_input: current_unsigned\n", r"torque_constant_nm_per_a must be > 0"),
        (
            "log:\n  efficiency: 1.2\n",
            r"log.efficiency: 1.2 is outside the physical range 0.01 .. 1",
        ),
        ("log:\n  no_load_current_a: -1\n", r"log.no_load_current_a: must be >= 0"),
        ("estimator:\n  filter_tau_s: fast\n", r"estimator.filter_tau_s: expected a number"),
        ("estimator:\n  max_gap_s: -1\n", r"estimator.max_gap_s: must be > 0"),
    ],
)
def test_bad_robot_keys(tmp_path, text, message):
    path = tmp_path / "robot.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError, match=message):
        load_robot(path)


def test_auto_and_lists_round_trip_through_robot_show(tmp_path):
    from slipcli.robot import render_robot

    robot = _with_log(Robot(), torque_left=("a", "b"))
    path = tmp_path / "robot.yaml"
    path.write_text(render_robot(robot), encoding="utf-8")
    loaded = load_robot(path)
    assert loaded.log.torque_left == ("a", "b") and loaded.estimator.filter_tau_s == "auto"


# --- torque inputs ----------------------------------------------------------------------


def _robot_current(kind: str, **extra) -> Robot:
    return _with_log(Robot(), torque_input=kind, torque_constant_nm_per_a=0.05, **extra)


def test_unsigned_current_takes_the_wheels_direction():
    omega = np.array([0.0, 0.0, 3.0, 1.0, 0.0, -2.0, -1.0, 0.0])
    signed = np.array([1.0, 2.0, 3.0, -1.0, -2.0, -4.0, 1.0, 2.0])
    torque = motor_torque_nm(np.abs(signed), _robot_current("current_unsigned"), omega)
    # at rest: the direction of the next motion (current flows before the wheel turns)
    np.testing.assert_array_equal(direction(omega), [1, 1, 1, 1, -1, -1, -1, -1])
    np.testing.assert_allclose(torque, 0.05 * np.abs(signed) * direction(omega))


def test_no_load_current_is_taken_off_against_the_motion():
    omega = np.array([2.0, 0.0, -2.0])
    robot = _robot_current("current", no_load_current_a=1.35)
    torque = motor_torque_nm(np.array([3.0, 3.0, -3.0]), robot, omega)
    np.testing.assert_allclose(torque, 0.05 * np.array([3 - 1.35, 3.0, -3 + 1.35]))


def test_power_gives_torque_away_from_rest():
    robot = _with_log(Robot(), torque_input="power", voltage="v", efficiency=0.8)
    omega_0 = 0.05 / robot.plant.r_over_g_m
    omega = np.array([10.0, 1.0, -0.5]) * omega_0
    torque = np.array([0.2, 0.2, -0.1])
    current = torque * omega / (0.8 * 12.0)  # electrical power = mechanical / efficiency
    got = motor_torque_nm(current, robot, omega, np.full(3, 12.0))
    np.testing.assert_allclose(got, torque * omega**2 / (omega**2 + omega_0**2), rtol=1e-12)
    assert got[0] == pytest.approx(0.2, rel=0.011)  # 10x omega_0: within 1 %


def test_power_from_the_ds5_stream(ds5_robot):
    """cI x VI through the motor (efficiency 0.8) against cM x K_t: same sign, same order."""
    frame = pd.read_csv(DS5)
    robot = _with_log(
        ds5_robot, torque_input="power", motor_torque="cI", voltage="VI", efficiency=0.8
    )
    power = log_from_columns("ds5", robot, {c: frame[c].to_numpy() for c in frame})
    current = log_from_columns("ds5", ds5_robot, {c: frame[c].to_numpy() for c in frame})
    fast = np.abs(np.gradient(current.angle_l_rad, current.time_s)) > 10  # > 0.5 m/s
    ratio = power.torque_l_nm[fast] / current.torque_l_nm[fast]
    assert np.median(ratio) == pytest.approx(0.69, abs=0.01)  # measured; a VESC is no ideal motor


def test_wheel_speed_in_mps_becomes_the_motor_angle(husky_robot):
    t = np.arange(0, 2.0001, 0.1)
    ones = np.ones_like(t)
    columns = {"time": t, "curL": 3 * ones, "curR": 3 * ones, "velL": ones, "velR": -ones}
    log = log_from_columns("mps", husky_robot, columns)
    assert log.angle_l_rad[-1] == pytest.approx(2.0 / 0.165 * 78.71, rel=1e-12)
    assert log.angle_r_rad[-1] == pytest.approx(-2.0 / 0.165 * 78.71, rel=1e-12)
    # unsigned current on the reversing side turns into a negative torque
    assert log.torque_r_nm[5] == pytest.approx(0.044 * (-3 + 1.35), rel=1e-12)
    assert log.torque_l_nm[5] == pytest.approx(0.044 * (3 - 1.35), rel=1e-12)


# --- IMU --------------------------------------------------------------------------------


def test_imu_is_carried_with_its_bias_from_still_wheels(husky_robot):
    frame = pd.read_csv(HUSKY)
    aligned = align(open_log(HUSKY, husky_robot), husky_robot)
    imu = aligned.imu
    assert imu is not None and imu.time_s.size == len(frame)
    # still: neither wheel turns on the row or its neighbours (the intervals either side)
    stands = (frame.velL == 0) & (frame.velR == 0)
    still = stands & stands.shift(1, fill_value=True) & stands.shift(-1, fill_value=True)
    assert still.sum() >= 10
    assert imu.accel_bias_mps2 == pytest.approx(float(np.median(frame.imu_ax[still])), abs=1e-9)
    np.testing.assert_array_equal(imu.gyro_z_rad_s, frame.imu_wz.to_numpy())


def test_imu_rows_at_their_own_rate_and_no_still_rows(ds5_robot, tmp_path):
    frame = pd.read_csv(DS5)
    frame.loc[frame.index % 5 != 0, ["imu_ax", "imu_wz"]] = np.nan
    log = open_log(_write(tmp_path, frame), ds5_robot)
    assert log.imu.time_s.size == 60 and log.imu.accel_bias_mps2 == 0.0
    assert any("IMU accelerometer bias unknown" in w for w in log.warnings)


def test_no_imu_columns_no_imu(husky_robot, tmp_path):
    frame = pd.read_csv(HUSKY).drop(columns=["imu_ax", "imu_wz"])
    assert open_log(_write(tmp_path, frame), husky_robot).imu is None


# --- info -------------------------------------------------------------------------------


def test_info_with_time_in_ns(ds5_robot):
    info = log_info(DS5, ds5_robot)
    t_ns = pd.read_csv(DS5).t_ns.to_numpy()
    assert info["duration_s"] == pytest.approx((t_ns[-1] - t_ns[0]) * 1e-9, abs=1e-9)
    assert info["start_s"] == pytest.approx(1651608966.734769, abs=1e-6)
    assert info["rate_hz"] == pytest.approx(1e9 / np.median(np.diff(t_ns)), rel=1e-9)
    text = format_info(info)
    assert "duration 15.515 s" in text and "sample rate 18.13 Hz" in text
    assert "torque         <- cM  [ok]" in text and "updated at 18.13 Hz" in text


def test_info_with_time_in_ms(tmp_path):
    frame = pd.DataFrame({"t": np.arange(0, 5000, 10), "torque_l": 0.0, "torque_r": 0.0})
    frame["enc_l"] = frame["enc_r"] = np.arange(500) * 0.01
    robot = Robot(log=LogMapping(time_unit="ms"))
    info = log_info(_write(tmp_path, frame), robot)
    assert info["duration_s"] == pytest.approx(4.99) and info["rate_hz"] == pytest.approx(100.0)


def test_info_shows_a_held_signal(tmp_path):
    t, angle, torque = _held_log()
    frame = pd.DataFrame({"t": t, "torque_l": torque, "torque_r": torque, "enc_l": angle})
    frame["enc_r"] = angle
    text = format_info(log_info(_write(tmp_path, frame), Robot()))
    assert "enc_l          updated at 1 Hz (held between updates)" in text


# --- end to end -------------------------------------------------------------------------


def test_husky_excerpt_runs_with_constants_and_mapping_only(husky_robot, tmp_path):
    assert husky_robot.estimator == EstimatorSettings()  # no estimator keys in the file
    run = run_estimate(HUSKY, REAL / "robot_husky.yaml", out_dir=tmp_path / "out")
    report = run.report
    assert report["rates"]["filter_tau_s"] == pytest.approx(3 / 6.5, rel=1e-6)
    assert report["rates"]["signals"]["velL"]["changes_hz"] == pytest.approx(0.489, abs=0.001)
    assert any("auto estimator settings" in w for w in report["warnings"])
    assert "health" in report and (tmp_path / "out" / "overview.png").is_file()
