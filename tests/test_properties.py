"""Property-based tests: valid random logs never crash nor give non-finite outputs; garbage
files give a SlipError, never another exception."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from slipcli.errors import SlipError
from slipcli.estimation.run import Method, estimate, observe
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.convert import log_from_columns
from slipcli.robot import Robot

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@st.composite
def random_logs(draw):
    """Standstill, creeping, reversing, saturated torque, locked wheels: all mixed at random."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(30, 3000))
    dt = 1e-3 * (1 + draw(st.floats(0, 0.5)) * rng.uniform(-1, 1, n))
    t = np.cumsum(dt)
    columns = {"t": t}
    mode = draw(st.sampled_from(["still", "random", "locked", "saturated"]))
    for side in ("l", "r"):
        if mode == "still":
            rate = np.zeros(n)
        elif mode == "locked":
            rate = np.where(np.arange(n) > n // 2, 0.0, 100.0)
        else:
            rate = np.cumsum(rng.normal(0, 20, n)) * draw(st.sampled_from([0.0, 1.0, -1.0]))
        columns[f"enc_{side}"] = np.cumsum(rate * dt)
        torque = rng.normal(0, 0.05, n)
        if mode == "saturated":
            torque = np.sign(torque) * 0.3
        columns[f"torque_{side}"] = torque
    if draw(st.booleans()):
        vo = np.full(n, np.nan)
        rows = np.unique(rng.integers(0, n, size=max(2, n // 200)))
        vo[rows] = rng.normal(0, 0.1, rows.size)
        columns.update(
            vo_x=vo,
            vo_y=np.where(np.isfinite(vo), 0.0, np.nan),
            vo_yaw=np.where(np.isfinite(vo), 0.0, np.nan),
        )
    columns["fdr"] = draw(st.sampled_from([0.0, 1.0, 16.0, 200.0]))
    return columns


@SETTINGS
@given(random_logs(), st.sampled_from(["auto", "rest", "moving"]))
def test_valid_random_logs_give_finite_estimates(columns, start):
    fdr = columns.pop("fdr")
    robot = Robot()
    robot = robot.__class__(
        plant=robot.plant.__class__(driving_resistance_n=fdr),
        estimator=robot.estimator.__class__(start=start),
        log=robot.log,
    )
    try:
        aligned = align(log_from_columns("random", robot, columns), robot)
    except SlipError:
        return  # e.g. too short for one step: refused with a message, fine
    for method in (Method.A, Method.B) if aligned.vo is not None else (Method.A,):
        try:
            est = estimate(aligned, robot, method)
        except SlipError:
            continue
        for name in ("x_m", "v_mps", "slip_l", "slip_r", "fdr_n", "x_wo_m", "v_wo_mps"):
            values = getattr(est, name)
            assert np.all(np.isfinite(values)), name
        assert np.all(np.abs(est.slip_l) <= 2.0 + 1e-9)
        assert np.all(est.fdr_n >= 0)


@SETTINGS
@given(random_logs(), st.sampled_from(["rest", "moving"]))
def test_fast_path_equals_velocity_form_of_reference(columns, start):
    """With epsilon above any speed, the reference steps the velocity form at every sample:
    the same discrete model as the compiled path, so they agree to rounding, stops, starts,
    reversals and VO updates included."""
    fdr = columns.pop("fdr")
    robot = Robot()
    robot = robot.__class__(
        plant=robot.plant.__class__(driving_resistance_n=fdr),
        estimator=robot.estimator.__class__(start=start, epsilon_mps=1e9),
        log=robot.log,
    )
    try:
        aligned = align(log_from_columns("random", robot, columns), robot)
    except SlipError:
        return
    for method in (Method.A, Method.B) if aligned.vo is not None else (Method.A,):
        try:
            fast = estimate(aligned, robot, method)
        except SlipError:
            continue
        ref = estimate(aligned, robot, method, reference=True)
        np.testing.assert_array_equal(fast.moving, ref.moving)
        np.testing.assert_allclose(fast.v_mps, ref.v_mps, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fast.x_m, ref.x_m, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fast.fdr_n, ref.fdr_n, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(fast.update_full, ref.update_full)


@SETTINGS
@given(random_logs(), st.sampled_from(["auto", "rest"]))
def test_never_leaves_rest_against_the_wheels(columns, start):
    """Issue 12, causes 1 and 5: the body leaves rest only where the mean wheel speed is
    above the still threshold, and in its direction; V_hat never opposes a moving flag."""
    fdr = columns.pop("fdr")
    robot = Robot()
    robot = robot.__class__(
        plant=robot.plant.__class__(driving_resistance_n=fdr),
        estimator=robot.estimator.__class__(start=start),
        log=robot.log,
    )
    try:
        aligned = align(log_from_columns("random", robot, columns), robot)
    except SlipError:
        return
    left, right = observe(aligned, robot)
    wheel = 0.5 * (left.wheel_speed_mps + right.wheel_speed_mps)
    for method in (Method.A, Method.B) if aligned.vo is not None else (Method.A,):
        try:
            est = estimate(aligned, robot, method)
        except SlipError:
            continue
        k = (
            est.start_index
            + 1
            + np.flatnonzero(est.moving[est.start_index + 1 :] & ~est.moving[est.start_index : -1])
        )
        assert np.all(np.abs(wheel[k]) > left.still_mps)
        assert np.all(est.v_mps[k] * wheel[k] >= 0)
        assert np.all(est.v_mps[~est.moving] == 0.0)


VALID_CSV = b"t,torque_l,torque_r,enc_l,enc_r,vo_x\n" + b"".join(
    f"{k / 1000:.3f},0.01,0.01,{k * 0.01:.3f},{k * 0.01:.3f},\n".encode() for k in range(60)
)


@SETTINGS
@given(st.binary(max_size=2000), st.sampled_from([".csv", ".csv.gz", ".parquet"]))
def test_garbage_files_raise_slip_error(tmp_path_factory, data, suffix):
    path = tmp_path_factory.mktemp("garbage") / f"log{suffix}"
    path.write_bytes(data)
    try:
        log = open_log(path, Robot())
        estimate(align(log, Robot()), Robot())
    except SlipError:
        pass


@SETTINGS
@given(st.data())
def test_mutated_csv_raises_slip_error_or_estimates(tmp_path_factory, data):
    raw = bytearray(VALID_CSV)
    for _ in range(data.draw(st.integers(1, 8))):
        pos = data.draw(st.integers(0, len(raw) - 1))
        action = data.draw(st.sampled_from(["flip", "cut", "insert"]))
        if action == "flip":
            raw[pos] = data.draw(st.integers(0, 255))
        elif action == "cut":
            del raw[pos:]
            if not raw:
                break
        else:
            raw[pos:pos] = data.draw(st.sampled_from([b",", b"\n", b"nan", b"-", b"e9", b'"']))
    path = tmp_path_factory.mktemp("mutated") / "log.csv"
    path.write_bytes(bytes(raw))
    try:
        est = estimate(align(open_log(path, Robot()), Robot()), Robot())
    except SlipError:
        return
    assert np.all(np.isfinite(est.x_m))
