"""slipcli batch: discovery, per-run robot files, gates, baseline, JUnit, jobs, Dask."""

from __future__ import annotations

import json
import shutil
from xml.etree import ElementTree

import pandas as pd
import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from slipcli.batch import discover, parse_gate, robot_for
from slipcli.cli import cli
from slipcli.errors import ConfigError


@pytest.fixture
def runs(tmp_path):
    """good runs, a corrupt one, a per-run override and a folder robot file."""
    root = tmp_path / "runs"
    (root / "terrain_b").mkdir(parents=True)
    shutil.copy(SAMPLE_LOGS / "paper.csv", root / "paper.csv")
    shutil.copy(SAMPLE_LOGS / "paper.csv", root / "paper_low.csv")
    (root / "paper_low.yaml").write_text("robot:\n  driving_resistance_n: 12\n")
    shutil.copy(SAMPLE_LOGS / "stop_and_go.csv.gz", root / "terrain_b" / "sg.csv.gz")
    (root / "terrain_b" / "robot.yaml").write_text("estimator:\n  gamma_1: 0.4\n  gamma_2: 0.6\n")
    (root / "broken.csv").write_text("t,torque_l\n0,1\n")
    (root / "notes.txt").write_text("not a log")
    return root


def run(*args):
    return CliRunner().invoke(cli, ["batch", *[str(a) for a in args]])


def test_discovery_order_and_overrides(runs):
    logs = discover(runs)
    assert [p.relative_to(runs).as_posix() for p in logs] == [
        "broken.csv",
        "paper.csv",
        "paper_low.csv",
        "terrain_b/sg.csv.gz",
    ]
    assert robot_for(runs / "paper_low.csv", None) == runs / "paper_low.yaml"
    assert robot_for(runs / "terrain_b" / "sg.csv.gz", None) == runs / "terrain_b" / "robot.yaml"
    assert robot_for(runs / "paper.csv", None) is None


def test_batch_summary_error_row_and_exit_code(runs, tmp_path):
    out = tmp_path / "out"
    result = run(runs, "--out", out, "--jobs", "1")
    assert result.exit_code == 1  # the broken run errored, the batch went on
    summary = json.loads((out / "summary.json").read_text())
    rows = {r["run"]: r for r in summary["runs"]}
    assert rows["broken.csv"]["status"] == "error"
    assert "missing required column" in rows["broken.csv"]["message"]
    assert rows["paper.csv"]["status"] == "ok" and rows["terrain_b/sg.csv.gz"]["status"] == "ok"
    # the per-run robot file (F_dr_hat0 = 12 N) was used for that run only
    report = json.loads((out / "paper_low" / "report.json").read_text())
    assert report["fdr"]["initial_n"] == 12.0
    assert json.loads((out / "paper" / "report.json").read_text())["fdr"]["initial_n"] == 16.0
    assert [(a["run"], a["method"]) for a in summary["aggregates"]] == [
        ("mean", "B"),
        ("median", "B"),
        ("worst", "B"),
    ]
    assert (out / "summary.csv").exists() and "| paper.csv |" in (out / "summary.md").read_text()


def test_gates_pass_and_fail(runs, tmp_path):
    (runs / "broken.csv").unlink()
    ok = run(
        runs,
        "--out",
        tmp_path / "a",
        "--fail-if",
        "rmse_m > 0.05",
        "--fail-if",
        "improvement < 0.5",
    )
    assert ok.exit_code == 0, ok.output
    bad = run(runs, "--out", tmp_path / "b", "--fail-if", "rmse_m > 0.008")
    assert bad.exit_code == 1
    assert "rmse_m > 0.008 (got" in bad.output


def test_unknown_metric_is_usage_error(runs, tmp_path):
    result = run(runs, "--out", tmp_path / "o", "--fail-if", "rmse > 1")
    assert result.exit_code == 2
    assert "unknown metric 'rmse'; metrics are: duration_s" in result.output
    with pytest.raises(ConfigError, match="expected METRIC OP NUMBER"):
        parse_gate("rmse_m is big")


def test_baseline_regression(runs, tmp_path):
    (runs / "broken.csv").unlink()
    first = run(runs, "--out", tmp_path / "first", "--method", "A")
    assert first.exit_code == 0
    (runs / "paper.yaml").write_text("robot:\n  driving_resistance_n: 15\n")  # worse F_dr
    second = run(
        runs,
        "--out",
        tmp_path / "second",
        "--method",
        "A",
        "--baseline",
        tmp_path / "first" / "summary.json",
    )
    assert second.exit_code == 1
    rows = {
        r["run"]: r for r in json.loads((tmp_path / "second" / "summary.json").read_text())["runs"]
    }
    assert (
        rows["paper.csv"]["status"] == "fail" and "rmse_m regressed" in rows["paper.csv"]["message"]
    )
    assert rows["terrain_b/sg.csv.gz"]["status"] == "ok"


def test_junit_parses(runs, tmp_path):
    junit = tmp_path / "report.xml"
    run(runs, "--out", tmp_path / "o", "--junit", junit, "--fail-if", "rmse_m > 0.008")
    suite = ElementTree.parse(junit).getroot()
    cases = suite.findall("testcase")
    assert len(cases) == 4 and suite.get("errors") == "1"
    failures = [c.find("failure") for c in cases if c.find("failure") is not None]
    assert failures and "rmse_m=" in failures[0].text


def test_method_both_skips_b_without_vo(tmp_path):
    root = tmp_path / "r"
    root.mkdir()
    frame = pd.read_csv(SAMPLE_LOGS / "paper.csv").drop(columns=["vo_x", "vo_y", "vo_yaw"])
    frame.to_csv(root / "novo.csv", index=False)
    result = run(root, "--out", tmp_path / "o", "--method", "both")
    assert result.exit_code == 0, result.output
    rows = json.loads((tmp_path / "o" / "summary.json").read_text())["runs"]
    assert [(r["method"], r["status"]) for r in rows] == [("A", "ok"), ("B", "skipped")]


def test_existing_output_needs_force(runs, tmp_path):
    (runs / "broken.csv").unlink()
    assert run(runs, "--out", tmp_path / "o").exit_code == 0
    again = run(runs, "--out", tmp_path / "o")
    assert again.exit_code == 2 and "already exists; use --force" in again.output
    assert run(runs, "--out", tmp_path / "o", "--force").exit_code == 0


def test_jobs_1_and_2_give_identical_summaries(runs, tmp_path):
    run(runs, "--out", tmp_path / "one", "--jobs", "1")
    run(runs, "--out", tmp_path / "two", "--jobs", "2")
    assert (tmp_path / "one" / "summary.csv").read_text() == (
        tmp_path / "two" / "summary.csv"
    ).read_text()


def test_dask_local_cluster(runs, tmp_path):
    distributed = pytest.importorskip("distributed")
    (runs / "broken.csv").unlink()
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        result = run(runs, "--out", tmp_path / "dask", "--scheduler", cluster.scheduler_address)
    assert result.exit_code == 0, result.output
    run(runs, "--out", tmp_path / "local", "--jobs", "1")
    assert (tmp_path / "dask" / "summary.csv").read_text() == (
        tmp_path / "local" / "summary.csv"
    ).read_text()
