"""Exports for other tools: --tum-all read back with evo (its APE equals the report's rmse),
B's continuous TUM track, and the refusals of the export options."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import SAMPLE_LOGS, simulated

from slipcli.errors import ConfigError, OutputError
from slipcli.estimation.methods import Method
from slipcli.estimation.run import Estimate
from slipcli.evaluation.tracks import continuous
from slipcli.pipeline import run_estimate
from slipcli.report.files import write_table


def _evo_rmse(folder, name: str) -> float:
    evo_file = pytest.importorskip("evo.tools.file_interface")
    from evo.core import metrics, sync

    ref = evo_file.read_tum_trajectory_file(str(folder / "truth.tum"))
    est = evo_file.read_tum_trajectory_file(str(folder / f"{name}.tum"))
    ref, est = sync.associate_trajectories(ref, est, max_diff=1e-4)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("straight")
    write_table(simulated(scenario="paper", seed=2), tmp / "run.csv")
    run = run_estimate(tmp / "run.csv", out_dir=tmp / "out", tum_all=tmp / "tum")
    return run, tmp


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("planar")
    write_table(simulated(scenario="figure8", seed=6), tmp / "f8.csv")
    run = run_estimate(
        tmp / "f8.csv",
        out_dir=tmp / "out",
        tum_all=tmp / "tum",
        tum_out=tmp / "est.tum",
        mcap_out=tmp / "est.mcap",
    )
    return run, tmp


def test_mcap_out_path_is_the_planar_pose_track(planar):
    """/slipcli/path: one foxglove.PosesInFrame at the first stamp holding the whole run's
    planar path, poses taken in order from /slipcli/pose (first and last included), each the
    trajectory's (x, y) at that time."""
    import json

    import pandas as pd

    _, tmp = planar
    messages = _messages(tmp / "est.mcap")
    assert set(messages) == {"/slipcli/pose", "/slipcli/state", "/slipcli/path"}
    (path_ns, path_bytes), *more = messages["/slipcli/path"]
    assert not more
    pose_ns = [t for t, _ in messages["/slipcli/pose"]]
    assert path_ns == pose_ns[0]
    path = json.loads(path_bytes)["poses"]
    poses = [json.loads(b)["pose"] for _, b in messages["/slipcli/pose"]]
    assert 100 < len(path) <= min(len(poses), 2000)
    assert path[0] == poses[0] and path[-1] == poses[-1]
    where = {json.dumps(p, sort_keys=True): i for i, p in enumerate(poses)}
    index = [where[json.dumps(p, sort_keys=True)] for p in path]
    assert index == sorted(index)
    traj = pd.read_csv(tmp / "out" / "trajectory.csv")
    t_s = traj["t"].to_numpy() - traj["t"].iloc[0]
    at = np.searchsorted(t_s, (np.array(pose_ns)[index] - pose_ns[0]) * 1e-9 - 1e-7)
    xy = np.array([[p["position"]["x"], p["position"]["y"]] for p in path])
    np.testing.assert_allclose(xy, traj[["x", "y"]].to_numpy()[at], atol=2e-6)
    assert np.ptp(xy[:, 1]) > 1.0  # a figure 8, not a line


def test_tum_all_straight_scored_by_evo_equals_report(straight):
    run, tmp = straight
    folder = tmp / "tum"
    names = {"estimate", "wheel_odometry", "vo_reset", "wheel_kf", "wheel_rts", "vo", "truth"}
    assert {p.stem for p in folder.glob("*.tum")} == names
    assert not (folder / "along").exists()
    stats = run.report["position"]["tracks"]
    for name in ("wheel_odometry", "vo_reset", "wheel_kf", "wheel_rts"):
        assert _evo_rmse(folder, name) == pytest.approx(stats[name]["rmse_m"], rel=0.01), name
    tum = run.report["tum"]
    assert run.report["method"] == "B" and "pre-update pose" in tum["estimate_track"]
    assert _evo_rmse(folder, "estimate") == pytest.approx(tum["position_rmse_m"], rel=0.01)
    # the continuous track takes each correction in late: never better than B's own track
    # (measured 1.24x here, 1.2-1.5x on paper, stop_and_go and long runs)
    ratio = tum["position_rmse_m"] / stats["estimate"]["rmse_m"]
    assert 1.1 < ratio < 1.4


def test_tum_all_planar_scored_by_evo_equals_report(planar):
    run, tmp = planar
    folder = tmp / "tum"
    assert {p.stem for p in folder.glob("*.tum")} == {
        "estimate", "wheel_odometry", "vo_reset", "vo", "truth"
    }  # fmt: skip
    stats = run.report["planar"]["tracks"]
    for name in ("wheel_odometry", "vo_reset"):
        rmse = stats[name]["position"]["rmse_m"]
        assert _evo_rmse(folder, name) == pytest.approx(rmse, rel=0.01), name
    tum = run.report["tum"]
    assert _evo_rmse(folder, "estimate") == pytest.approx(tum["planar_position_rmse_m"], rel=0.01)
    along = run.report["position"]["tracks"]
    for name in ("wheel_odometry", "vo_reset", "wheel_kf", "wheel_rts"):
        rmse = along[name]["rmse_m"]
        assert _evo_rmse(folder / "along", name) == pytest.approx(rmse, rel=0.01), name
    assert _evo_rmse(folder / "along", "estimate") == pytest.approx(
        tum["position_rmse_m"], rel=0.01
    )
    # --tum is --tum-all's estimate.tum
    assert (tmp / "est.tum").read_bytes() == (folder / "estimate.tum").read_bytes()


def test_b_tum_track_has_no_reset_jumps(straight):
    run, tmp = straight
    est = run.estimate
    raw_step = np.max(np.abs(np.diff(est.x_m)))
    tum = np.loadtxt(tmp / "tum" / "estimate.tum")
    truth = np.loadtxt(tmp / "tum" / "truth.tum")
    step = np.max(np.abs(np.diff(tum[:, 1])))
    truth_step = np.max(np.abs(np.diff(truth[:, 1])))
    assert raw_step > 10 * truth_step  # B's resets: millimetres within one sample
    assert step < 1.5 * truth_step + 2e-6  # the TUM track moves no faster than the robot


def test_continuous_keeps_the_pre_update_pose_and_takes_the_correction_in():
    """Drift growing at 4 mm/s between VO poses 1 s apart, reset at each: the continuous track
    holds the pre-update pose at each reset and takes the 4 mm correction in until the next,
    so it runs a constant 4 mm ahead of the truth, and after the last pose closes up in 1 s."""
    t = np.arange(0, 5.0005, 0.001)
    true_x = 0.2 * t + 0.01 * np.sin(t)
    updates = np.array([1.0, 2.0, 3.0, 4.0])
    prev = np.concatenate(([0.0], updates))[np.searchsorted(updates, t, side="right")]
    drift = 0.004 * (t - prev) * np.where(prev < 4.0, 1.0, 0.0)
    k = np.searchsorted(t, updates)
    drift[k] = 0.0  # reset at the update sample
    est = Estimate(
        method=Method.B, time_s=t, x_m=true_x + drift, v_mps=t, slip_l=t, slip_r=t, fdr_n=t,
        moving=t > 0, x_wo_m=t, v_wo_mps=t, force_sum_n=t, start_index=0,
        update_time_s=t[k], update_dx_m=np.zeros(4), update_fdr_n=np.zeros(4),
        update_full=np.ones(4, bool), fdr0_n=16.0,
    )  # fmt: skip
    out = continuous(est.x_m, t, est)
    # each reset is found as the step less the step before it: off by x'' dt^2 (1e-8 m here)
    tol = 0.01 * 0.001**2
    assert np.array_equal(out[: k[0]], est.x_m[: k[0]])  # before the first pose: as estimated
    np.testing.assert_allclose(out[k[0] : k[-1]] - true_x[k[0] : k[-1]], 0.004, atol=tol)
    closing = 0.004 * (1.0 - (t[k[-1] :] - 4.0))
    np.testing.assert_allclose(out[k[-1] :] - true_x[k[-1] :], closing, atol=tol)
    assert np.max(np.abs(np.diff(out))) < np.max(np.abs(np.diff(true_x))) + 1e-5  # no jumps
    as_a = dataclasses.replace(est, method=Method.A)
    assert np.array_equal(continuous(est.x_m, t, as_a), est.x_m)  # A does not jump


def test_tum_all_inside_the_output_folder_is_refused(tmp_path):
    write_table(simulated(scenario="paper", seed=2), tmp_path / "run.csv")
    with pytest.raises(OutputError, match="--tum-all must not be or lie inside"):
        run_estimate(tmp_path / "run.csv", out_dir=tmp_path / "out", tum_all=tmp_path / "out" / "t")
    assert not (tmp_path / "out").exists()


def test_tum_all_existing_folder_needs_force(tmp_path):
    write_table(simulated(scenario="paper", seed=2), tmp_path / "run.csv")
    (tmp_path / "tum").mkdir()
    with pytest.raises(OutputError, match="tum: already exists; use --force"):
        run_estimate(tmp_path / "run.csv", out_dir=tmp_path / "out", tum_all=tmp_path / "tum")
    assert not (tmp_path / "out").exists()


# ---- info: start times as dates ----------------------------------------------------------


def test_info_prints_epoch_start_as_iso_utc(tmp_path):
    from slipcli.logs.info import format_info, log_info
    from slipcli.robot import Robot

    t = 1651608966.734769 + np.arange(0, 2.0, 0.01)  # 2022-05-03 20:16:06.734769 UTC
    cols = {"t": t, "torque_l": 0 * t, "torque_r": 0 * t, "enc_l": 0 * t, "enc_r": 0 * t}
    write_table(cols, tmp_path / "run.csv")
    info = log_info(tmp_path / "run.csv", Robot())
    assert info["start_utc"] == "2022-05-03T20:16:06.734769Z"
    assert info["end_utc"] == "2022-05-03T20:16:08.724769Z"
    assert "(start 2022-05-03T20:16:06.734769Z, end 2022-05-03T20:16:08.724769Z)" in format_info(
        info
    )


def test_info_keeps_relative_time_in_seconds():
    from slipcli.logs.info import format_info, iso_utc, log_info
    from slipcli.robot import Robot

    info = log_info(SAMPLE_LOGS / "paper.csv", Robot())
    assert info["start_utc"] is None
    assert "(start 0.000000 s, end 14.000000 s; not dates)" in format_info(info)
    assert iso_utc(0.0) is None and iso_utc(float("nan")) is None


# ---- --version and tab completion: no heavy imports ------------------------------------


def _imported(env_extra: dict[str, str], *args: str) -> tuple[str, set[str]]:
    """stdout and the top-level modules a `python -m slipcli ARGS` run imported."""
    import os
    import subprocess
    import sys

    env = {**os.environ, **env_extra}
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "from slipcli.cli import main; main()", *args],
        capture_output=True, text=True, env=env, check=False, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-500:]
    modules = {
        line.split("|")[-1].strip().split(".")[0]
        for line in proc.stderr.splitlines()
        if line.startswith("import time:")
    }
    return proc.stdout, modules


HEAVY = {"numpy", "numba", "pandas", "matplotlib", "pyarrow", "mcap", "scipy"}


def test_version_names_the_dependencies_without_importing_them():
    from importlib import metadata

    from slipcli import __version__

    out, modules = _imported({}, "--version")
    for name in ("numpy", "numba", "mcap"):
        assert f"{name} {metadata.version(name)}" in out
    assert out.startswith(f"slipcli {__version__} (Python ")
    assert not modules & HEAVY


def test_tab_completion_of_estimate_options_stays_light():
    words = {"COMP_WORDS": "slipcli estimate --tum", "COMP_CWORD": "2"}
    out, modules = _imported({"_SLIPCLI_COMPLETE": "bash_complete", **words})
    assert "plain,--tum-all" in out.splitlines()
    assert not modules & HEAVY  # the --skip-damaged callback once loaded the readers here


# ---- batch summary.png -----------------------------------------------------------------


def test_batch_writes_summary_png(tmp_path):
    import shutil

    from click.testing import CliRunner
    from PIL import Image

    from slipcli.cli import cli

    (tmp_path / "runs").mkdir()
    shutil.copy(SAMPLE_LOGS / "paper.csv", tmp_path / "runs" / "paper.csv")
    (tmp_path / "runs" / "broken.csv").write_text("t,torque_l\n0,1\n")
    args = ["batch", str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--jobs", "1"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 1, result.output  # the broken run fails the batch
    with Image.open(tmp_path / "out" / "summary.png") as image:
        width, height = image.size
    assert width == 810 and 250 < height < 400  # 9 in at 90 dpi; two runs, one method


def test_summary_figure_without_a_reference_says_so(tmp_path):
    from slipcli.report.plots import summary_figure

    rows = [{"run": "a.csv", "method": "B", "rmse_m": None}]
    summary_figure(rows, tmp_path / "s.png")
    assert (tmp_path / "s.png").stat().st_size > 5_000


# ---- --mcap-out-with-input -------------------------------------------------------------


def _messages(path) -> dict[str, list[tuple[int, bytes]]]:
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


def test_mcap_out_with_input_copies_every_input_message(tmp_path):
    from slipcli.pipeline import SimulateOptions, run_simulate

    log = tmp_path / "run.mcap"
    run_simulate(log, SimulateOptions(scenario="paper", seed=2))
    before = log.read_bytes()
    run_estimate(
        log, out_dir=tmp_path / "out", mcap_out=tmp_path / "res.mcap", mcap_with_input=True
    )
    assert log.read_bytes() == before  # the input is never touched
    source, result = _messages(log), _messages(tmp_path / "res.mcap")
    assert set(result) == set(source) | {"/slipcli/pose", "/slipcli/state", "/slipcli/path"}
    for topic, messages in source.items():
        assert result[topic] == messages, topic  # same times, same bytes, same order
    plain = tmp_path / "plain.mcap"
    run_estimate(log, out_dir=tmp_path / "out2", mcap_out=plain)
    assert set(_messages(plain)) == {"/slipcli/pose", "/slipcli/state", "/slipcli/path"}


def test_mcap_out_with_input_needs_mcap_out(tmp_path):
    with pytest.raises(ConfigError, match="--mcap-out-with-input copies the input into --mcap"):
        run_estimate(SAMPLE_LOGS / "paper.csv", out_dir=tmp_path / "o", mcap_with_input=True)
    assert not (tmp_path / "o").exists()


def test_mcap_out_with_input_of_a_table_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="paper.csv: --mcap-out-with-input copies the topics"):
        run_estimate(
            SAMPLE_LOGS / "paper.csv",
            out_dir=tmp_path / "o",
            mcap_out=tmp_path / "r.mcap",
            mcap_with_input=True,
        )
    assert not (tmp_path / "o").exists() and not (tmp_path / "r.mcap").exists()


def test_cli_export_options_are_wired(tmp_path):
    from click.testing import CliRunner

    from slipcli.cli import cli

    args = ["estimate", str(SAMPLE_LOGS / "paper.csv"), "--out", str(tmp_path / "o")]
    result = CliRunner().invoke(cli, [*args, "--mcap-out-with-input"])
    assert result.exit_code == 2 and "give it" in result.output
    result = CliRunner().invoke(cli, [*args, "--tum-all", str(tmp_path / "o" / "t")])
    assert result.exit_code != 0 and "--tum-all must not be or lie inside" in result.output
