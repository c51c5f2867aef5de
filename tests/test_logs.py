"""Reading logs: column mapping, gz and Parquet, unit conversions, alignment, bad input."""

from __future__ import annotations

import gzip

import numpy as np
import pandas as pd
import pytest
from conftest import aligned_from, simulated

from slipcli.errors import LogFormatError
from slipcli.estimation.run import Method, estimate
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.robot import EstimatorSettings, Robot, load_robot

CANONICAL = [
    "t",
    "torque_l",
    "torque_r",
    "enc_l",
    "enc_r",
    "vo_x",
    "vo_y",
    "vo_yaw",
    "gt_x",
    "gt_v",
]


@pytest.fixture(scope="module")
def paper():
    return simulated(scenario="paper", seed=1)


def _frame(columns, names=CANONICAL):
    return pd.DataFrame({n: columns[n] for n in names})


def _robot(tmp_path, text):
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    return load_robot(path)


def test_csv_gz_and_parquet_read_the_same(tmp_path, paper):
    frame = _frame(paper)
    frame.to_csv(tmp_path / "a.csv", index=False)
    frame.to_csv(tmp_path / "a.csv.gz", index=False)
    frame.to_parquet(tmp_path / "a.parquet")
    logs = [open_log(tmp_path / n, Robot()) for n in ("a.csv", "a.csv.gz", "a.parquet")]
    for log in logs:
        np.testing.assert_array_equal(log.time_s, paper["t"])
        np.testing.assert_array_equal(log.angle_l_rad, paper["enc_l"])
        np.testing.assert_array_equal(log.vo.x_m, paper["vo_x"][np.isfinite(paper["vo_x"])])
        np.testing.assert_array_equal(log.truth.x_m, paper["gt_x"])


def test_other_column_names_through_robot_file(tmp_path, paper):
    renamed = {
        "t": "stamp",
        "torque_l": "tq_left",
        "torque_r": "tq_right",
        "enc_l": "pos_left",
        "enc_r": "pos_right",
        "vo_x": "cam_x",
        "gt_x": "ref_x",
    }
    frame = _frame(paper).rename(columns=renamed)
    frame.to_csv(tmp_path / "b.csv", index=False)
    robot = _robot(
        tmp_path,
        "log:\n"
        + "".join(
            f"  {key}: {renamed[col]}\n"
            for key, col in [
                ("time", "t"),
                ("torque_left", "torque_l"),
                ("torque_right", "torque_r"),
                ("encoder_left", "enc_l"),
                ("encoder_right", "enc_r"),
                ("vo_x", "vo_x"),
                ("truth_x", "gt_x"),
            ]
        ),
    )
    log = open_log(tmp_path / "b.csv", robot)
    np.testing.assert_array_equal(log.torque_r_nm, paper["torque_r"])
    assert log.vo is not None and log.truth is not None


def _estimate_x(columns, robot=None):
    return estimate(aligned_from(columns, robot), robot or Robot(), Method.A).x_m


def test_wrapped_encoders_are_unwrapped(paper):
    wrapped = dict(paper)
    for side in ("enc_l", "enc_r"):
        wrapped[side] = np.mod(paper[side] + np.pi, 2 * np.pi) - np.pi
    assert np.ptp(wrapped["enc_l"]) < 2 * np.pi
    np.testing.assert_allclose(_estimate_x(wrapped), _estimate_x(paper), atol=1e-9)


def test_wheel_side_current_and_counts_convert(tmp_path, paper):
    g, k_t, cpr = 31.0, 0.05, 4096
    other = dict(paper)
    for side in ("l", "r"):
        # wheel-side counts that wrap like a 16-bit counter, and motor current
        counts = np.round(paper[f"enc_{side}"] / g / (2 * np.pi) * cpr)
        other[f"enc_{side}"] = np.mod(counts, 2**16)
        other[f"torque_{side}"] = paper[f"torque_{side}"] / k_t
    robot = _robot(
        tmp_path,
        "log:\n  encoder_side: wheel\n  encoder_input: counts\n"
        f"  counts_per_rev: {cpr}\n  torque_input: current\n"
        f"  torque_constant_nm_per_a: {k_t}\n",
    )
    log = aligned_from(other, robot)
    np.testing.assert_allclose(log.torque_l_nm, paper["torque_l"], rtol=1e-12)
    # 4096 counts per wheel turn is coarser than the 14-bit motor encoder: 1.5 mrad at the motor
    assert np.max(np.abs(log.angle_l_rad - paper["enc_l"])) < 2 * np.pi / cpr * g
    x = estimate(log, robot, Method.A).x_m
    # against the same angles in radians: the estimate depends on the encoder's resolution
    same = dict(paper)
    for side in ("l", "r"):
        same[f"enc_{side}"] = np.round(paper[f"enc_{side}"] / g / (2 * np.pi) * cpr) * (
            2 * np.pi / cpr * g
        )
    assert abs(x[-1] - _estimate_x(same)[-1]) < 0.01


def test_velocity_input_integrates_to_angle(tmp_path, paper):
    other = dict(paper)
    for side in ("l", "r"):
        other[f"enc_{side}"] = np.gradient(paper[f"enc_{side}"], paper["t"])
    robot = _robot(tmp_path, "log:\n  encoder_input: velocity_rad_s\n")
    log = aligned_from(other, robot)
    assert abs(log.angle_l_rad[-1] - paper["enc_l"][-1]) < 0.01 * paper["enc_l"][-1]


def test_dropped_samples_align_to_uniform_grid(paper):
    rng = np.random.default_rng(5)
    n = paper["t"].size
    keep = np.unique(np.r_[0, rng.choice(n, size=int(n * 0.8), replace=False), n - 1])
    aligned = aligned_from({k: v[keep] for k, v in paper.items()})
    assert np.allclose(np.diff(aligned.time_s), 1e-3)
    x = estimate(aligned, Robot(), Method.A).x_m
    assert abs(x[-1] - _estimate_x(paper)[-1]) < 0.01


def test_irregular_sample_times(paper):
    # Samples taken at random times (mean 1 kHz, gaps up to ~10 ms), as an irregular logger
    # would: angles are the true angles at those times, torque the command then in force.
    rng = np.random.default_rng(6)
    n, t_end = paper["t"].size, paper["t"][-1]
    t = np.unique(np.round(np.r_[0.0, rng.uniform(0, t_end, n), t_end], 6))
    held = np.clip(np.searchsorted(paper["t"], t, side="right") - 1, 0, n - 1)
    irregular = {"t": t, "gt_x": np.interp(t, paper["t"], paper["gt_x"])}
    for side in ("l", "r"):
        irregular[f"torque_{side}"] = paper[f"torque_{side}"][held]
        irregular[f"enc_{side}"] = np.interp(t, paper["t"], paper[f"enc_{side}"])
    assert np.std(np.diff(t)) > 0.5e-3
    aligned = aligned_from(irregular)
    np.testing.assert_allclose(aligned.time_s, paper["t"])
    assert np.median(np.abs(aligned.angle_l_rad - paper["enc_l"])) < 1e-3
    assert np.mean(aligned.torque_l_nm == paper["torque_l"]) > 0.4
    x = estimate(aligned, Robot(), Method.A).x_m
    # The 2-5 ms torque spike of the sudden step is sampled only a few times here, which
    # loses about 0.3 N s of impulse (8 mm/s); over the remaining 5 s that is 4 cm.
    assert abs(x[-1] - _estimate_x(paper)[-1]) < 0.05


def test_torque_is_held_between_samples():
    t = np.array([0.0, 0.0005, 0.003, 0.004, 0.005, 0.006, 0.007, 0.008, 0.009, 0.010])
    cols = {
        "t": t,
        "torque_l": np.arange(10.0),
        "torque_r": np.arange(10.0),
        "enc_l": t * 2,
        "enc_r": t * 2,
    }
    aligned = aligned_from(cols)
    np.testing.assert_array_equal(aligned.torque_l_nm[:4], [0.0, 1.0, 1.0, 2.0])
    np.testing.assert_allclose(aligned.angle_l_rad, aligned.time_s * 2)


# --- bad input: one test per case, asserting the message ---------------------------------


def _csv(tmp_path, text, name="bad.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


HEADER = "t,torque_l,torque_r,enc_l,enc_r\n"


def test_missing_columns_lists_the_found_ones(tmp_path):
    path = _csv(tmp_path, "t,torque_l,enc_l\n0,0,0\n0.001,0,0\n")
    with pytest.raises(
        LogFormatError,
        match=r"missing required column\(s\) torque_r, enc_r;"
        r" columns are: t, torque_l, enc_l",
    ):
        open_log(path, Robot())


def test_non_numeric_cell_names_line_and_column(tmp_path):
    path = _csv(tmp_path, HEADER + "0,0,0,0,0\n0.001,0,abc,0,0\n")
    with pytest.raises(LogFormatError, match=r"line 3, column 'torque_r': not a number: 'abc'"):
        open_log(path, Robot())


@pytest.mark.parametrize("value", ["nan", "inf", ""])
def test_nan_inf_empty_in_required_column(tmp_path, value):
    path = _csv(tmp_path, HEADER + "0,0,0,0,0\n0.001,0,0," + value + ",0\n0.002,0,0,0,0\n")
    with pytest.raises(LogFormatError, match=r"line 3, column 'enc_l': .* in a required column"):
        open_log(path, Robot())


def test_decreasing_timestamps(tmp_path):
    path = _csv(tmp_path, HEADER + "0,0,0,0,0\n0.002,0,0,0,0\n0.001,0,0,0,0\n")
    with pytest.raises(LogFormatError, match=r"decreasing time at sample 3: 0.002 then 0.001"):
        open_log(path, Robot())


def test_repeated_timestamps(tmp_path):
    path = _csv(tmp_path, HEADER + "0,0,0,0,0\n0.001,0,0,0,0\n0.001,0,0,0,0\n")
    with pytest.raises(LogFormatError, match=r"repeated time at sample 3"):
        open_log(path, Robot())


def test_long_gap_is_refused(tmp_path):
    rows = [f"{t:.3f},0,0,0,0" for t in np.arange(0, 0.05, 0.001)]
    rows += [f"{t:.3f},0,0,0,0" for t in np.arange(0.5, 0.55, 0.001)]
    path = _csv(tmp_path, HEADER + "\n".join(rows) + "\n")
    with pytest.raises(LogFormatError, match=r"gap of 0.451 s .* longer than estimator.max_gap_s"):
        align(open_log(path, Robot()), Robot())


def test_rate_too_low_for_filter(tmp_path):
    rows = [f"{t:.2f},0,0,0,0" for t in np.arange(0, 1, 0.02)]
    path = _csv(tmp_path, HEADER + "\n".join(rows) + "\n")
    robot = Robot(estimator=EstimatorSettings(filter_tau_s=0.01, sample_time_s=0.001))
    with pytest.raises(LogFormatError, match=r"sample rate 50 Hz is too low .* tau = 10 ms"):
        align(open_log(path, robot), robot)


def test_degrees_declared_as_radians_warns(paper):
    degrees = dict(paper)
    degrees["enc_l"] = np.degrees(paper["enc_l"])
    warnings = aligned_from(degrees).warnings
    assert any("left encoder implies a wheel speed" in w and "degrees" in w for w in warnings)


def test_torque_far_too_large_warns(paper):
    big = dict(paper)
    big["torque_r"] = paper["torque_r"] * 1000
    assert any("right torque up to" in w for w in aligned_from(big).warnings)


def test_missing_file(tmp_path):
    with pytest.raises(LogFormatError, match=r"no such file"):
        open_log(tmp_path / "none.csv", Robot())


def test_directory(tmp_path):
    with pytest.raises(LogFormatError, match=r"is a directory"):
        open_log(tmp_path, Robot())


def test_empty_file(tmp_path):
    with pytest.raises(LogFormatError, match=r"file is empty"):
        open_log(_csv(tmp_path, ""), Robot())


def test_header_only(tmp_path):
    with pytest.raises(LogFormatError, match=r"no data rows"):
        open_log(_csv(tmp_path, HEADER), Robot())


def test_unknown_extension(tmp_path):
    with pytest.raises(LogFormatError, match=r"unknown log type '.txt'; supported: .csv"):
        open_log(_csv(tmp_path, HEADER, "log.txt"), Robot())


def test_csv_that_is_something_else(tmp_path):
    path = tmp_path / "photo.csv"
    path.write_bytes(gzip.compress(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 20))
    with pytest.raises(LogFormatError, match=r"photo.csv: (not a readable CSV|missing required)"):
        open_log(path, Robot())


def test_bad_parquet(tmp_path):
    path = tmp_path / "x.parquet"
    path.write_text("not parquet at all")
    with pytest.raises(LogFormatError, match=r"not a readable Parquet file"):
        open_log(path, Robot())


def test_unreadable_file(tmp_path):
    import os

    path = _csv(tmp_path, HEADER + "0,0,0,0,0\n")
    path.chmod(0)
    if os.access(path, os.R_OK):  # root reads anything
        pytest.skip("running as a user who can read mode-000 files")
    with pytest.raises(LogFormatError, match=r"permission denied"):
        open_log(path, Robot())


def test_invalid_utf8_cell(tmp_path):
    path = tmp_path / "bytes.csv"
    path.write_bytes(HEADER.encode() + b"0,0,0,0,0\n0.001,0,\xc6\xff,0,0\n")
    with pytest.raises(LogFormatError, match=r"line 3, column 'torque_r': not text"):
        open_log(path, Robot())


def test_absurd_magnitude_is_refused(tmp_path):
    path = _csv(tmp_path, HEADER + "0,0,0,0,0\n0.001,0,0,1e300,0\n0.002,0,0,0,0\n")
    with pytest.raises(LogFormatError, match=r"left encoder at sample 2 is 1e\+300, beyond"):
        open_log(path, Robot())


def test_nanosecond_integer_time_column(tmp_path, paper):
    frame = _frame(paper)
    frame["t"] = np.round(paper["t"] * 1e9).astype(np.int64) + 1_700_000_000 * 10**9  # epoch ns
    frame.to_parquet(tmp_path / "ns.parquet")
    robot = _robot(tmp_path, "log:\n  time_unit: ns\n")
    log = open_log(tmp_path / "ns.parquet", robot)
    assert log.start_ns == 1_700_000_000 * 10**9
    np.testing.assert_allclose(log.time_s, paper["t"], atol=1e-12)
    x = estimate(align(log, robot), robot, Method.A).x_m
    np.testing.assert_allclose(x, _estimate_x(paper), atol=1e-9)


def test_float_epoch_seconds(tmp_path, paper):
    frame = _frame(paper)
    frame["t"] = paper["t"] + 1_765_000_000.0  # epoch seconds as text: 0.24 us resolution
    frame.to_csv(tmp_path / "epoch.csv", index=False)
    log = open_log(tmp_path / "epoch.csv", Robot())
    assert abs(log.start_ns - 1_765_000_000 * 10**9) < 1000
    x = estimate(align(log, Robot()), Robot(), Method.A).x_m
    assert np.max(np.abs(x - _estimate_x(paper))) < 1e-3


@pytest.mark.parametrize(("unit", "per_s"), [("ms", 10**3), ("us", 10**6), ("ns", 10**9)])
def test_integer_stamps_convert_to_the_nearest_double(unit, per_s):
    """Integer stamps in ms/us/ns become the correctly rounded seconds (a division by the
    exact per-second count); multiplying by 1e-3 or 1e-9 lands one ulp off for many stamps
    (11000033 ns * 1e-9 = 0.011000033000000001)."""
    from fractions import Fraction

    from slipcli.logs.convert import relative_time

    raw = 1_700_000_000 * per_s + np.arange(0, 20_000, dtype=np.int64) * 1_000_003
    time_s, start_ns = relative_time(raw, unit)
    assert start_ns == 1_700_000_000 * 10**9
    nearest = np.array([float(Fraction(int(d), per_s)) for d in raw - raw[0]])
    assert np.array_equal(time_s, nearest)
