"""slipcli tune-fdr: recovers a known F_dr (and a + b|V|), with an interval; refuses what
cannot be fitted; --write keeps the user's robot file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import simulated

from slipcli.cli import cli
from slipcli.errors import LogFormatError
from slipcli.pipeline import run_tune
from slipcli.report.files import write_table


def _log(tmp_path, name, **kwargs):
    cols = simulated(**kwargs)
    write_table(cols, tmp_path / name)
    return tmp_path / name, cols


def _moving_mean_fdr(cols):
    moving = np.abs(cols["gt_v"]) > 0.01
    return float(np.mean(cols["gt_fdr"][moving]))


@pytest.fixture(scope="module")
def three_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tune")
    return [_log(tmp, f"run{s}.csv", scenario="long", seed=s, duration_s=60.0) for s in (1, 2, 3)]


def test_one_run_recovers_fdr_within_2_percent_and_interval_covers(three_runs, tmp_path):
    path, cols = three_runs[0]
    result = run_tune([path], out_dir=tmp_path / "t")
    fit = result.report["fit"]["fdr_n"]
    truth = _moving_mean_fdr(cols)
    assert abs(fit["value"] - truth) < 0.02 * truth
    assert fit["low_95"] <= truth <= fit["high_95"]
    run_ = result.report["runs"][0]
    assert run_["rmse_after_m"] <= run_["rmse_before_m"]
    assert abs(run_["estimation_b_mean_fdr_n"] - truth) < 0.02 * truth  # the cross-check
    assert (tmp_path / "t" / "tune.png").read_bytes()[:4] == b"\x89PNG"


def test_several_runs_are_tighter(three_runs, tmp_path):
    one = run_tune([three_runs[0][0]], out_dir=tmp_path / "one").report["fit"]["fdr_n"]
    all_ = run_tune([p for p, _ in three_runs], out_dir=tmp_path / "all").report
    fit = all_["fit"]["fdr_n"]
    truth = np.mean([_moving_mean_fdr(c) for _, c in three_runs])
    assert fit["high_95"] - fit["low_95"] < one["high_95"] - one["low_95"]
    assert fit["low_95"] <= truth <= fit["high_95"]
    assert len(all_["runs"]) == 3 and all("fdr_n" in r["fit"] for r in all_["runs"])


def test_linear_model_recovers_both_coefficients(tmp_path):
    logs = [
        _log(
            tmp_path,
            f"lin{s}.csv",
            scenario="long",
            seed=s,
            duration_s=60.0,
            fdr_n=12.0,
            fdr_speed_coeff_ns_per_m=20.0,
            fdr_amplitude_n=0.0,
        )[0]
        for s in (1, 2)
    ]
    report = run_tune(logs, model="linear", out_dir=tmp_path / "t").report
    assert abs(report["fit"]["fdr_n"]["value"] - 12.0) < 0.02 * 12.0
    assert abs(report["fit"]["speed_coeff_ns_per_m"]["value"] - 20.0) < 0.05 * 20.0


def test_vo_reference_without_truth(tmp_path):
    cols = simulated(scenario="long", seed=1, duration_s=60.0)
    for key in ("gt_x", "gt_v", "gt_slip_l", "gt_slip_r", "gt_fdr"):
        cols.pop(key)
    write_table(cols, tmp_path / "vo.csv")
    report = run_tune([tmp_path / "vo.csv"], out_dir=tmp_path / "t").report
    assert report["reference"] == "vo"
    assert abs(report["fit"]["fdr_n"]["value"] - 16.0) < 0.03 * 16.0


def test_refuses_without_reference(tmp_path):
    cols = simulated(scenario="paper")
    keep = {k: cols[k] for k in ("t", "torque_l", "torque_r", "enc_l", "enc_r")}
    write_table(keep, tmp_path / "bare.csv")
    with pytest.raises(LogFormatError, match="no reference to fit F_dr against"):
        run_tune([tmp_path / "bare.csv"], out_dir=tmp_path / "t")


def test_refuses_robot_that_never_moved(tmp_path):
    t = np.arange(0, 5, 1e-3)
    zeros = np.zeros_like(t)
    write_table(
        {
            "t": t,
            "torque_l": zeros,
            "torque_r": zeros,
            "enc_l": zeros,
            "enc_r": zeros,
            "gt_x": zeros,
        },
        tmp_path / "parked.csv",
    )
    with pytest.raises(LogFormatError, match="the robot never moved"):
        run_tune([tmp_path / "parked.csv"], out_dir=tmp_path / "t")


def test_refuses_too_little_motion(tmp_path):
    cols = simulated(scenario="paper")
    short = {k: v[1000:1400] for k, v in cols.items()}  # 0.4 s of starting to roll
    short["gt_x"] = short["gt_x"] + np.linspace(0, 0.06, short["t"].size)
    write_table(short, tmp_path / "short.csv")
    with pytest.raises(LogFormatError, match="too little motion to tell F_dr apart"):
        run_tune([tmp_path / "short.csv"], out_dir=tmp_path / "t")


def test_write_keeps_comments_and_cli(three_runs, tmp_path):
    robot = tmp_path / "mine.yaml"
    robot.write_text(
        "# my robot, weighed 2026-12-01\nrobot:\n  mass_kg: 30.6  # with battery\n"
        "  driving_resistance_n: 10  # first guess\n"
    )
    result = CliRunner().invoke(
        cli,
        [
            "tune-fdr",
            str(three_runs[0][0]),
            "--robot",
            str(robot),
            "--write",
            str(tmp_path / "tuned.yaml"),
            "--out",
            str(tmp_path / "t"),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    fitted = json.loads(result.output)["fit"]["fdr_n"]["value"]
    text = (tmp_path / "tuned.yaml").read_text()
    assert "# my robot, weighed 2026-12-01" in text and "# with battery" in text
    assert "# first guess" in text and f"driving_resistance_n: {float(f'{fitted:.6g}')}" in text
    again = CliRunner().invoke(
        cli,
        [
            "tune-fdr",
            str(three_runs[0][0]),
            "--write",
            str(tmp_path / "tuned.yaml"),
            "--out",
            str(tmp_path / "u"),
        ],
    )
    assert again.exit_code == 2 and "already exists" in again.output


# --- issue 13: a global fit that never makes things worse; torque gain; honest intervals ---


def _tune_columns(cols, tmp_path, name, gain=1.0, drop_truth=False):
    cols = dict(cols)
    cols["torque_l"] = cols["torque_l"] * gain
    cols["torque_r"] = cols["torque_r"] * gain
    if drop_truth:
        for key in ("gt_x", "gt_v", "gt_slip_l", "gt_slip_r", "gt_fdr"):
            cols.pop(key)
    write_table(cols, tmp_path / name)
    return tmp_path / name


@pytest.mark.parametrize(
    ("fdr_n", "amplitude_n", "vo_rate_hz", "reference", "terrain"),
    [
        (14.0, 0.0, 1.0, "truth", "alumina"),  # the runs A-D, unseen seeds
        (12.0, 1.0, 1.0, "truth", "concrete"),
        (14.0, 3.0, 1.0, "truth", "alumina"),
        (15.0, 1.0, 0.2, "truth", "alumina"),
        (13.0, 1.0, 0.2, "vo", "alumina"),
        (12.0, 0.5, 1.0, "vo", "alumina"),
        (8.0, 0.5, 1.0, "truth", "alumina"),  # the ends of the range
        (24.0, 0.5, 0.5, "vo", "alumina"),
    ],
)
def test_fit_from_built_in_start_within_3_percent_and_never_worse(
    tmp_path, fdr_n, amplitude_n, vo_rate_hz, reference, terrain
):
    cols = simulated(
        scenario="long",
        seed=7,
        duration_s=40.0,
        fdr_n=fdr_n,
        fdr_amplitude_n=amplitude_n,
        vo_rate_hz=vo_rate_hz,
        terrain=terrain,
    )
    truth = _moving_mean_fdr(cols)
    path = _tune_columns(cols, tmp_path, "run.csv", drop_truth=reference == "vo")
    report = run_tune([path], out_dir=tmp_path / "t", reference=reference).report
    fit = report["fit"]["fdr_n"]
    assert abs(fit["value"] - truth) < 0.03 * truth
    assert fit["low_95"] <= truth <= fit["high_95"]
    assert report["rmse_fit_m"] <= report["rmse_start_m"]
    assert report["runs"][0]["rmse_after_m"] <= report["runs"][0]["rmse_before_m"]


def test_interval_covers_the_truth_in_about_95_percent_of_runs():
    """24 short runs, F_dr 8-24 N drifting +-0.5 N: coverage within the binomial band of
    95 % (P(X <= 19 | n = 24, p = 0.95) = 3 %), and the intervals are not vacuous."""
    from conftest import aligned_from

    from slipcli.evaluation import tune
    from slipcli.robot import Robot

    hits, widths = [], []
    for seed in range(24):
        fdr = float(np.random.default_rng(seed).uniform(8, 24))
        cols = simulated(scenario="long", seed=100 + seed, duration_s=30.0, fdr_n=fdr)
        truth = _moving_mean_fdr(cols)
        run = tune.prepare("sim", aligned_from(cols), Robot(), "truth")
        f = tune.fit([run], (tune.FDR,), np.array([16.0]))
        hits.append(f.low[0] <= truth <= f.high[0])
        widths.append(f.high[0] - f.low[0])
    assert sum(hits) >= 20
    assert np.median(widths) < 0.05 * 16.0  # under 0.8 N wide: an interval, not a shrug


def test_joint_interval_covers_the_truth_per_parameter():
    """Joint F_dr + torque-gain fits on 8 unseen 40 s runs (seeds 860-867, F_dr 8-24 N,
    torque column 0.6-1.5x; F_dr constant on even seeds, drifting +-0.5 N on odd ones): the
    interval covers the true moving mean F_dr and the true gain on at least 7 of 8 runs
    each, and is not vacuous. The interval before the valley's profile coordinates covered
    4 and 6 of these 8 (its Jacobian's slope along the valley was 5.6x off); 40 seeds per
    case: `python bench/bench_tune.py --coverage 40 [--fdr-amplitude 0]`."""
    from conftest import aligned_from

    from slipcli.evaluation import tune
    from slipcli.robot import Robot

    hits, half = [], []
    for k, seed in enumerate(range(860, 868)):
        rng = np.random.default_rng(seed)
        fdr = float(rng.uniform(8, 24))
        gain = float(np.exp(rng.uniform(np.log(0.6), np.log(1.5))))
        cols = simulated(
            scenario="long", seed=seed, duration_s=40.0, fdr_n=fdr, fdr_amplitude_n=0.5 * (k % 2)
        )
        truth = np.array([_moving_mean_fdr(cols), 1.0 / gain])
        cols["torque_l"] = cols["torque_l"] * gain
        cols["torque_r"] = cols["torque_r"] * gain
        run = tune.prepare("sim", aligned_from(cols), Robot(), "truth")
        f = tune.fit([run], (tune.FDR, tune.SCALE), np.array([16.0, 1.0]))
        hits.append((f.low <= truth) & (truth <= f.high))
        half.append((f.high - f.low) / 2 / truth)
    assert np.all(np.sum(hits, axis=0) >= 7)
    # measured: median half-widths 5.2 % (F_dr) and 1.8 % (gain)
    assert np.all(np.median(half, axis=0) < [0.10, 0.03])


def test_torque_gain_is_calibrated_jointly_with_fdr(tmp_path):
    """A torque column 1.25x the true torque: torque_scale 0.8 +- 3 %, F_dr within 3 %."""
    cols = simulated(scenario="long", seed=1, duration_s=60.0, fdr_n=14.0)
    truth = _moving_mean_fdr(cols)
    path = _tune_columns(cols, tmp_path, "gain.csv", gain=1.25)
    result = run_tune(
        [path], out_dir=tmp_path / "t", torque_scale=True, write=tmp_path / "tuned.yaml"
    )
    fit = result.report["fit"]
    assert abs(fit["torque_scale"]["value"] - 0.8) < 0.03 * 0.8
    assert abs(fit["fdr_n"]["value"] - truth) < 0.03 * truth
    # the fitted values' errors go together along the F_dr / gain valley (F_dr* rises with
    # the gain); whether the log separates them is the force balance's correlation
    assert 0.9 < result.report["correlation"]["fdr_n/torque_scale"] < 1.0
    assert abs(result.report["separability"]["fdr_n/torque_scale"]) < 0.99
    assert result.report["rmse_fit_m"] < 0.1 * result.report["rmse_start_m"]
    from slipcli.robot import SIGNIFICANT_DIGITS, load_robot

    tuned = load_robot(tmp_path / "tuned.yaml").plant

    def written(value: float) -> float:  # set_plant_values rounds to SIGNIFICANT_DIGITS
        return float(f"{value:.{SIGNIFICANT_DIGITS}g}")

    assert tuned.torque_scale == written(fit["torque_scale"]["value"])
    assert tuned.driving_resistance_n == written(fit["fdr_n"]["value"])


@pytest.mark.parametrize(("gain", "fdr_n"), [(0.6, 20.0), (1.5, 10.0)])
def test_torque_gain_ends_of_the_range(tmp_path, gain, fdr_n):
    cols = simulated(scenario="long", seed=1, duration_s=60.0, fdr_n=fdr_n)
    truth = _moving_mean_fdr(cols)
    path = _tune_columns(cols, tmp_path, "gain.csv", gain=gain)
    fit = run_tune([path], out_dir=tmp_path / "t", torque_scale=True).report["fit"]
    assert abs(fit["torque_scale"]["value"] * gain - 1.0) < 0.03
    assert abs(fit["fdr_n"]["value"] - truth) < 0.03 * truth


def test_refuses_torque_gain_from_constant_speed_only(tmp_path):
    from slipcli.robot import Plant
    from slipcli.sim.plant import TERRAINS, SimConfig, simulate

    cols = simulate(
        SimConfig(
            plant=Plant(),
            terrain=TERRAINS["alumina"],
            speed_ref_mps=lambda t: np.full_like(t, 0.15),
            duration_s=32.0,
            fdr_mean_n=14.0,
        )
    )
    cruise = {k: v[2000:] for k, v in cols.items()}  # after the start: constant speed only
    cruise["t"] = cruise["t"] - cruise["t"][0]
    write_table(cruise, tmp_path / "cruise.csv")
    with pytest.raises(LogFormatError, match="cannot tell fdr_n from torque_scale apart"):
        run_tune([tmp_path / "cruise.csv"], out_dir=tmp_path / "t", torque_scale=True)
    assert not (tmp_path / "t").exists()


def test_method_b_against_vo(tmp_path):
    """--method B is fitted on B's own drift over each VO interval, not on A's positions."""
    cols = simulated(scenario="long", seed=3, duration_s=40.0, fdr_n=14.0)
    path = _tune_columns(cols, tmp_path, "b.csv", drop_truth=True)
    b = run_tune([path], out_dir=tmp_path / "b", method="B").report
    a = run_tune([path], out_dir=tmp_path / "a").report
    assert b["method"] == "B" and b["reference"] == "vo"
    assert b["rmse_fit_m"] <= b["rmse_start_m"]
    assert b["rmse_fit_m"] < 0.05 < a["rmse_start_m"]  # B's drift per VO interval is small
    assert b["fit"]["fdr_n"]["value"] != pytest.approx(a["fit"]["fdr_n"]["value"], abs=1e-6)


@pytest.mark.parametrize("method", ["kalman", "smoothed"])
def test_refuses_the_kalman_methods(tmp_path, method):
    """kalman / smoothed estimate F_dr as a state: the robot file's value is only their
    prior, so there is nothing to fit; refused before anything is written."""
    from slipcli.errors import ConfigError

    path, _ = _log(tmp_path, "k.csv", scenario="long", seed=3, duration_s=20.0)
    with pytest.raises(ConfigError, match=f"--method {method}: tune-fdr fits A or B only"):
        run_tune([path], out_dir=tmp_path / "t", reference="vo", method=method)
    assert not (tmp_path / "t").exists()


def test_says_so_when_the_fit_sits_on_a_bound(tmp_path):
    cols = simulated(scenario="long", seed=2, duration_s=30.0, fdr_n=0.0, fdr_amplitude_n=0.0)
    path = _tune_columns(cols, tmp_path, "free.csv")
    report = run_tune([path], out_dir=tmp_path / "t").report
    assert report["fit"]["fdr_n"]["value"] < 0.3
    assert any("lower bound 0 N" in w for w in report["warnings"])


def test_start_at_the_optimum_is_kept(tmp_path, three_runs):
    """From a robot file holding the best value, the fit cannot do worse."""
    path = three_runs[0][0]
    first = run_tune([path], out_dir=tmp_path / "a").report
    robot = tmp_path / "best.yaml"
    robot.write_text(f"robot:\n  driving_resistance_n: {first['fit']['fdr_n']['value']}\n")
    again = run_tune([path], robot, out_dir=tmp_path / "b").report
    assert again["rmse_fit_m"] <= again["rmse_start_m"]
    assert again["fit"]["fdr_n"]["value"] == pytest.approx(first["fit"]["fdr_n"]["value"], 1e-3)


def test_cli_torque_scale_prints_correlation(three_runs, tmp_path):
    result = CliRunner().invoke(
        cli,
        ["tune-fdr", str(three_runs[0][0]), "--torque-scale", "--out", str(tmp_path / "t")],
    )
    assert result.exit_code == 0, result.output
    assert "torque_scale =" in result.output and "correlation fdr_n/torque_scale" in result.output
    assert (tmp_path / "t" / "tune.png").read_bytes()[:4] == b"\x89PNG"


# --- the traction bound off: the physical model tune-fdr fits ------------------------------

# Largest fast-vs-reference gaps measured on paper.csv with F_dr_hat = 12 N (x m, v m/s,
# F_dr after updates N), per (method, traction_bound); tolerances are 3x these.
BOUND_GAP = {
    ("A", True): (2.16e-6, 1.04e-4, 0.0),
    ("A", False): (1.70e-5, 1.12e-5, 0.0),
    ("B", True): (2.19e-5, 1.29e-4, 3.07e-5),
    ("B", False): (2.19e-5, 1.29e-4, 2.62e-5),
}


@pytest.mark.parametrize("method", ["A", "B"])
def test_traction_bound_off_fast_path_matches_reference(method):
    """MotionProblem.traction_bound is honoured by both integrators, and they agree either
    way: with the bound V_hat never outruns pushing wheels (by more than their resolution);
    without it (F_dr_hat 4 N low) V_hat overtakes them and A runs away by metres (eq. (2)
    alone)."""
    import dataclasses

    from conftest import SAMPLE_LOGS, robot_with_fdr

    from slipcli.estimation.reference import integrate_reference
    from slipcli.estimation.run import Method, build_problem, observe
    from slipcli.estimation.sre import integrate_fast
    from slipcli.logs import open_log
    from slipcli.logs.align import align

    robot = robot_with_fdr(12.0)
    aligned = align(open_log(SAMPLE_LOGS / "paper.csv", robot), robot)
    problem = build_problem(aligned, robot, Method(method), observe(aligned, robot, reference=True))
    assert problem.traction_bound  # the estimate the user runs keeps the bound
    wheel, force = problem.wheel_speed(), problem.force_sum_n
    # pushing forward on both ends of the step: the bound applies there
    push = np.concatenate([[False], (force[1:] > 12.0) & (force[:-1] > 12.0)]) & (wheel > 0.01)
    ends = {}
    for bound in (True, False):
        p = dataclasses.replace(problem, traction_bound=bound)
        fast, ref = integrate_fast(p), integrate_reference(p)
        gap_x, gap_v, gap_f = BOUND_GAP[(method, bound)]
        assert np.max(np.abs(fast.x_m - ref.x_m)) <= 3 * gap_x
        assert np.max(np.abs(fast.v_mps - ref.v_mps)) <= 3 * gap_v
        np.testing.assert_array_equal(fast.moving, ref.moving)
        np.testing.assert_array_equal(fast.update_full, ref.update_full)
        np.testing.assert_allclose(fast.update_fdr_n, ref.update_fdr_n, rtol=0, atol=3 * gap_f)
        for out in (fast, ref):
            beyond = out.moving & push & (out.v_mps > wheel + p.still_mps * (1 + 1e-9))
            # measured without the bound: A 9564 samples past the wheels, B 1638
            assert np.count_nonzero(beyond) == 0 if bound else np.count_nonzero(beyond) > 1000
        ends[bound] = fast.x_m[-1]
    if method == "A":  # measured: 1.94 m with the bound, 9.54 m without (truth 1.69 m)
        assert ends[False] - ends[True] > 5.0


# --- tune3: block sandwich intervals, every basin refined, VO along the path ----------------


def test_block_contributions_add_up_to_the_residual():
    """The sandwich's blocks split the residual exactly (telescoping), with the carried
    velocity error cut at each stop."""
    from slipcli.evaluation.tune_interval import blocks, contributions

    rng = np.random.default_rng(840)
    t = np.arange(300) * 0.1
    moving = np.ones(300, dtype=bool)
    moving[50:80] = moving[200:210] = False
    r = np.cumsum(np.cumsum(rng.normal(size=300))) * 0.01
    r[50:80], r[200:210] = r[49], r[199]
    edges = blocks(t, moving)
    assert list(edges) == [0, 79, 129, 179, 209, 259, 299]  # drive starts, then every 5 s
    u = contributions(t, r, moving, edges)
    np.testing.assert_allclose(u.sum(axis=0), r - r[0], rtol=0, atol=1e-12)
    assert np.all(u[0, 80:] == u[0, 79])  # the first drive ended at rest: no carry after it
    # a block inside a drive carries its velocity error until the drive stops (at 200), not
    # to the end of the run (which the block holding the stop then cancelled over its rest)
    assert np.all(u[2, 200:] == u[2, 200]) and u[2, 199] != u[2, 180]


def test_score_spread_takes_the_lag_one_terms_within_each_run():
    """Adjacent blocks' scores: a velocity error left by one block is taken back by the next
    (negative lag-1 correlation), so the spread of their sum is less than the independent
    sum of squares; Newey-West with one lag (weight 1/2) counts that, within a run only."""
    from slipcli.evaluation.tune_interval import score_spread

    alternating = np.array([[1.0], [-1.0], [1.0], [-1.0]])
    assert score_spread([alternating])[0, 0] == pytest.approx(4.0 - 0.5 * 2 * 3)
    # two runs: no cross term between the last block of one and the first of the next
    assert score_spread([alternating[:2], alternating[2:]])[0, 0] == pytest.approx(2 * 1.0)
    rng = np.random.default_rng(3)
    psi = rng.normal(size=(50, 2))
    spread = score_spread([psi])
    assert np.all(np.linalg.eigvalsh(spread) > 0)  # Bartlett's weights: positive definite
    cross = psi[1:].T @ psi[:-1]
    np.testing.assert_allclose(spread, psi.T @ psi + 0.5 * (cross + cross.T))


@pytest.mark.parametrize("scale0", [0.25, 4.0])
def test_joint_fit_finds_the_same_optimum_from_far_starts(tmp_path, scale0):
    """The outer scan's grid moves with the start (start / 10 .. start * 10, 1.78x steps);
    refining every local minimum and its bracket finds the same optimum from any start."""
    from conftest import aligned_from

    from slipcli.evaluation import tune
    from slipcli.robot import Robot

    cols = simulated(scenario="long", seed=1, duration_s=60.0, fdr_n=14.0)
    truth = _moving_mean_fdr(cols)
    cols["torque_l"] = cols["torque_l"] * 1.25
    cols["torque_r"] = cols["torque_r"] * 1.25
    run = tune.prepare("sim", aligned_from(cols), Robot(), "truth")
    f = tune.fit([run], (tune.FDR, tune.SCALE), np.array([16.0, scale0]))
    assert abs(f.params[1] - 0.8) < 0.03 * 0.8
    assert abs(f.params[0] - truth) < 0.03 * truth


def test_vo_reference_along_the_path_on_a_figure8():
    """--reference vo on a turning log: VO taken along the path (as Estimate.vo_along_m),
    not projected on the first pose's direction (there the figure 8 folds onto a line and
    tune-fdr refused it: 1 N moved the position by 0.32 mm rms). Measured: 14.007 N for a
    true moving mean of 14.008 N, interval 13.89 .. 14.12 N."""
    from conftest import aligned_from

    from slipcli.evaluation import tune
    from slipcli.robot import Robot

    cols = simulated(scenario="figure8", seed=830, fdr_n=14.0)
    truth = _moving_mean_fdr(cols)
    aligned = aligned_from(cols)
    for reference in ("vo", "truth"):  # truth: its distance along its own path, not gt_x
        run = tune.prepare("sim", aligned, Robot(), reference, "A")
        f = tune.fit([run], (tune.FDR,), np.array([16.0]))
        assert abs(f.params[0] - truth) < 0.01 * truth
        assert f.low[0] <= truth <= f.high[0]


# --- issue 15: track width factor and turning resistance (--turning) ------------------------


def test_track_width_factor_minimises_the_heading_error():
    """chi from the heading (least squares on yaw increments): the wheels' heading with the
    fitted chi is closer to the truth's than with chi 10 % either side, and than chi = 1.
    Measured on this skid-steer run: chi 1.381; heading rmse 0.25 rad against 1.96 at 1."""
    from conftest import aligned_from

    from slipcli.estimation.planar import wheel_yaw
    from slipcli.evaluation.tune_turning import fit_track_width_factor, robot_with_chi
    from slipcli.robot import Robot

    cols = simulated(scenario="skid_turns", seed=850, fdr_n=14.0, fdr_amplitude_n=0.0)
    aligned = aligned_from(cols)
    chi = fit_track_width_factor([("sim", aligned)], Robot(), "truth")
    true_yaw = np.interp(aligned.time_s, cols["t"], np.unwrap(cols["gt_yaw"]))

    def heading_rmse(factor: float) -> float:
        yaw = wheel_yaw(aligned, robot_with_chi(Robot(), factor))
        return float(np.sqrt(np.mean((yaw - (true_yaw - true_yaw[0])) ** 2)))

    best = heading_rmse(chi.value)
    assert best < heading_rmse(0.9 * chi.value) and best < heading_rmse(1.1 * chi.value)
    assert best < 0.2 * heading_rmse(1.0)
    assert chi.low < chi.value < chi.high and chi.high - chi.low < 0.2


def test_turning_term_takes_the_body_yaw_rate_from_the_gyro():
    """The turning resistance acts on the body's yaw rate (sim.planar). On a skid-steer run
    with chi fitted on the truth's heading, the wheels' rate at that chi is 18 % high where
    the robot drives (measured 1.184x; the body turns faster than Omega_w in place), the
    gyro's less the heading's bias within 5 % (measured 1.003x)."""
    from conftest import aligned_from

    from slipcli.estimation.planar import heading_of
    from slipcli.estimation.run import observe
    from slipcli.estimation.turning import turn_rate_rad_s
    from slipcli.evaluation.tune_turning import fit_track_width_factor, robot_with_chi
    from slipcli.robot import Robot

    cols = simulated(scenario="skid_turns", seed=850, fdr_n=14.0, fdr_amplitude_n=0.0)
    aligned = aligned_from(cols)
    chi = fit_track_width_factor([("sim", aligned)], Robot(), "truth").value
    robot = robot_with_chi(Robot(), chi)
    left, right = observe(aligned, robot)
    speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
    heading = heading_of(aligned, robot, *speeds, fused_vo=False, smooth=False)
    t = aligned.time_s
    body = np.abs(np.interp(t, cols["t"], np.gradient(np.unwrap(cols["gt_yaw"]), cols["t"])))
    driving = np.abs(np.interp(t, cols["t"], cols["gt_v"])) > 0.05
    gyro = np.abs(turn_rate_rad_s(aligned, robot, *speeds, heading))
    wheels = np.abs(turn_rate_rad_s(aligned, robot, *speeds, None))
    assert np.sum(gyro[driving]) / np.sum(body[driving]) == pytest.approx(1.0, abs=0.05)
    assert np.sum(wheels[driving]) / np.sum(body[driving]) > 1.15


@pytest.fixture(scope="module")
def skid_tune(tmp_path_factory):
    """tune-fdr --turning on two skid-steer runs (c_turn 10 N s/rad, F_dr 14 N) against VO."""
    tmp = tmp_path_factory.mktemp("skid")
    paths = []
    for seed in (850, 851):
        cols = simulated(scenario="skid_turns", seed=seed, fdr_n=14.0, fdr_amplitude_n=0.0)
        paths.append(_tune_columns(cols, tmp, f"skid{seed}.csv", drop_truth=True))
    result = run_tune(paths, out_dir=tmp / "t", reference="vo", turning=True, write=tmp / "w.yaml")
    return result, tmp


def test_turning_resistance_interval_covers_the_truth(skid_tune):
    """c's interval covers the true 10 N s/rad. It missed while the turning term took the
    wheels' yaw rate Omega_w at the one fitted chi: the body turns at 0.83-0.87 Omega_w on
    arcs (where the resistance acts) and 1.25 Omega_w in place, so c came out 7.25
    [5.1, 9.4]; on the gyro's rate (estimation.turning) 9.28 [7.56, 11.00]. On 10 single
    skid_turns runs (seeds 852-861) c is covered 9/10 (before 6/10; the miss, seed 853,
    11.02 [10.57, 11.47], also misses with the simulator's exact yaw rate)."""
    fit = skid_tune[0].report["fit"]["turning_resistance_ns_per_rad"]
    assert fit["low_95"] <= 10.0 <= fit["high_95"], fit
    assert abs(fit["value"] - 10.0) < 1.5, fit


def test_turning_fits_fdr_and_turning_resistance_with_intervals(skid_tune):
    """Two skid-steer runs (simulated c_turn 10 N s/rad, F_dr 14 N) against VO: the F_dr
    interval covers the truth (measured: F_dr 14.02 [13.74, 14.30] N; c in the test above),
    --write writes chi and c."""
    result, tmp_path = skid_tune
    fit = result.report["fit"]
    assert fit["fdr_n"]["low_95"] <= 14.0 <= fit["fdr_n"]["high_95"], fit["fdr_n"]
    assert abs(fit["fdr_n"]["value"] - 14.0) < 0.05 * 14.0
    assert 1.2 < fit["track_width_factor"]["value"] < 1.5
    assert result.report["rmse_fit_m"] < 0.2 * result.report["rmse_start_m"]
    from slipcli.robot import load_robot

    plant = load_robot(tmp_path / "w.yaml").plant
    assert plant.track_width_factor == pytest.approx(fit["track_width_factor"]["value"], 1e-5)
    assert plant.turning_resistance_ns_per_rad == pytest.approx(
        fit["turning_resistance_ns_per_rad"]["value"], 1e-5
    )


def test_turning_refused_on_a_straight_log(three_runs, tmp_path):
    with pytest.raises(LogFormatError, match=r"the wheels turned by only 0 deg in all"):
        run_tune([three_runs[0][0]], out_dir=tmp_path / "t", reference="vo", turning=True)
    assert not (tmp_path / "t").exists()


def test_cli_turning_prints_the_track_width_factor(tmp_path):
    cols = simulated(scenario="skid_turns", seed=850, fdr_n=14.0, fdr_amplitude_n=0.0)
    path = _tune_columns(cols, tmp_path, "skid.csv")
    result = CliRunner().invoke(
        cli, ["tune-fdr", str(path), "--turning", "--out", str(tmp_path / "t")]
    )
    assert result.exit_code == 0, result.output
    assert "track_width_factor = 1.38" in result.output
    assert "turning_resistance_ns_per_rad =" in result.output


def test_joint_fit_finds_a_basin_between_two_gain_grid_points():
    """Seed 818 (F_dr 8.4 N, torque column 0.69x): the profile at gains 1.0 and 1.78 (grid
    points) is 1.50 and 0.45 m rms, its only scan minimum 0.41 m at 5.6; the truth's basin
    (0.17 m) lies between 1.0 and 1.78. Before the affine seed the fit returned 112.9 N and
    gain 4.48; now F_dr and the gain are within 1.2 % / 0.2 %."""
    from conftest import aligned_from

    from slipcli.evaluation import tune
    from slipcli.robot import Robot

    rng = np.random.default_rng(818)
    fdr = float(rng.uniform(8, 24))
    gain = float(np.exp(rng.uniform(np.log(0.6), np.log(1.5))))
    cols = simulated(scenario="long", seed=818, duration_s=40.0, fdr_n=fdr)
    truth = _moving_mean_fdr(cols)
    cols["torque_l"] = cols["torque_l"] * gain
    cols["torque_r"] = cols["torque_r"] * gain
    run = tune.prepare("sim", aligned_from(cols), Robot(), "truth")
    f = tune.fit([run], (tune.FDR, tune.SCALE), np.array([16.0, 1.0]))
    assert abs(f.params[1] * gain - 1.0) < 0.01
    assert abs(f.params[0] - truth) < 0.03 * truth


def test_joint_fit_finds_a_narrow_basin_inside_the_scan_bracket():
    """Seed 827 of bench_tune --coverage, F_dr constant (21.07 N, torque column 1.046x): the
    profile in the gain is a V +-3-5 % wide around the truth (6 mm rms) with plateaus beside
    it (116 mm at the scan point 1.0, 130 mm above); Brent over the scan point's bracket
    0.56 .. 1.78 ended on the plateau (1.27) and the fit kept the scan point: F_dr 23.96 N,
    gain 1.0, 116 mm rms where the truth gives 38 mm. The affine seed (0.914, 4 % off, its
    own profile 172 mm) lies in the basin; its bracket is searched now."""
    from conftest import aligned_from

    from slipcli.evaluation import tune
    from slipcli.robot import Robot

    rng = np.random.default_rng(827)
    fdr = float(rng.uniform(8, 24))
    gain = float(np.exp(rng.uniform(np.log(0.6), np.log(1.5))))
    cols = simulated(scenario="long", seed=827, duration_s=40.0, fdr_n=fdr, fdr_amplitude_n=0.0)
    truth = _moving_mean_fdr(cols)
    cols["torque_l"] = cols["torque_l"] * gain
    cols["torque_r"] = cols["torque_r"] * gain
    run = tune.prepare("sim", aligned_from(cols), Robot(), "truth")
    f = tune.fit([run], (tune.FDR, tune.SCALE), np.array([16.0, 1.0]))
    at_truth = run.residual({tune.FDR: truth, tune.SCALE: 1.0 / gain})
    assert f.rmse_fit_m < float(np.sqrt(np.mean(at_truth**2)))
    assert abs(f.params[1] * gain - 1.0) < 0.01
    assert abs(f.params[0] - truth) < 0.01 * truth
