"""slipcli batch: discovery, per-run robot files, gates, baseline, JUnit, jobs, Dask."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import time
from pathlib import Path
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
    # summary.csv: rounded to 6 decimals like trajectory.csv; summary.json keeps full values
    csv_rows = {r["run"]: r for r in pd.read_csv(out / "summary.csv").to_dict("records")}
    for name in ("paper.csv", "terrain_b/sg.csv.gz"):
        for key in ("rmse_m", "duration_s", "improvement", "drift_pct", "fdr_final_n"):
            assert csv_rows[name][key] == round(rows[name][key], 6), (name, key)
    cells = (out / "summary.csv").read_text().replace("\n", ",").split(",")
    decimals = [len(c.split(".")[1]) for c in cells if re.fullmatch(r"-?\d+\.\d+", c)]
    assert decimals and max(decimals) <= 6
    assert any(len(str(rows["paper.csv"][k]).split(".")[-1]) > 6 for k in ("rmse_m", "max_m"))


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
    with pytest.raises(ConfigError, match=r"expected \[METHOD:\]METRIC OP NUMBER"):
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


# Issue 16: a batch that survives anything.


@pytest.fixture
def quick_plots(monkeypatch):
    """The overview plot is the slowest part of a run and irrelevant here (forked workers
    inherit the patch)."""
    import slipcli.pipeline.estimate as pipeline

    monkeypatch.setattr(pipeline, "overview_figure", lambda *a, **k: Path(a[4]).write_bytes(b"png"))


def _small_log(path: Path, rows: int = 3001) -> None:
    lines = (SAMPLE_LOGS / "paper.csv").read_text().splitlines()
    path.write_text("\n".join(lines[:rows]) + "\n")


def _digest(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def test_batch_of_20_with_a_hang_a_killed_worker_and_a_corrupt_file(
    tmp_path, monkeypatch, quick_plots
):
    """The issue's done check: 17 ok rows, 3 error rows, a summary and exit 1."""
    import slipcli.batch.run as batch_run

    root = tmp_path / "runs"
    root.mkdir()
    for i in range(17):
        _small_log(root / f"run{i:02d}.csv")
    _small_log(root / "hang.csv")
    _small_log(root / "kill.csv")
    (root / "corrupt.csv").write_bytes(b"t,torque_l\n\x00\xff\x17garbage\n")
    real = batch_run.run_estimate

    def faulty(log, *args, **kwargs):
        if Path(log).name == "hang.csv":
            time.sleep(60)
        if Path(log).name == "kill.csv":
            os.kill(os.getpid(), signal.SIGKILL)
        return real(log, *args, **kwargs)

    monkeypatch.setattr(batch_run, "run_estimate", faulty)
    out = tmp_path / "out"
    started = time.monotonic()
    result = run(root, "--out", out, "--jobs", "2", "--timeout", "3")
    assert time.monotonic() - started < 30
    assert result.exit_code == 1, result.output
    rows = {r["run"]: r for r in json.loads((out / "summary.json").read_text())["runs"]}
    assert len(rows) == 20
    assert sum(r["status"] == "ok" for r in rows.values()) == 17
    assert rows["hang.csv"]["message"] == "timed out after 3 s; the run was stopped"
    assert rows["kill.csv"]["message"] == "worker died (SIGKILL); the run was lost"
    assert rows["corrupt.csv"]["status"] == "error" and rows["corrupt.csv"]["message"]
    assert (out / "summary.csv").is_file() and (out / "summary.md").is_file()
    assert not (out / "hang").exists() and not (out / "kill").exists()
    assert not [p for p in out.rglob(".*") if p.name != ".slipcli-output"]  # no leftovers


def test_killed_worker_with_jobs_1(runs, tmp_path, monkeypatch, quick_plots):
    import slipcli.batch.run as batch_run

    real = batch_run.run_estimate

    def faulty(log, *args, **kwargs):
        if Path(log).name == "paper.csv":
            os.kill(os.getpid(), signal.SIGKILL)
        return real(log, *args, **kwargs)

    monkeypatch.setattr(batch_run, "run_estimate", faulty)
    result = run(runs, "--out", tmp_path / "o", "--jobs", "1")
    assert result.exit_code == 1
    rows = {r["run"]: r for r in json.loads((tmp_path / "o" / "summary.json").read_text())["runs"]}
    assert rows["paper.csv"]["message"] == "worker died (SIGKILL); the run was lost"
    assert rows["paper_low.csv"]["status"] == rows["terrain_b/sg.csv.gz"]["status"] == "ok"


def test_force_keeps_earlier_results_until_the_new_summary_is_written(
    runs, tmp_path, monkeypatch, quick_plots
):
    import slipcli.batch.run as batch

    out = tmp_path / "o"
    assert run(runs, "--out", out).exit_code == 1  # broken.csv errors
    before = _digest(out)
    assert run(runs, "--out", out).exit_code == 2  # exists, no --force

    def boom(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(batch, "summary_markdown", boom)
    interrupted = run(runs, "--out", out, "--force")
    assert interrupted.exit_code == 130 and "nothing new was written" in interrupted.output
    assert _digest(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "runs"]
    monkeypatch.undo()
    (runs / "broken.csv").unlink()
    rerun = run(runs, "--out", out, "--force")  # a rerun after a failure works
    assert rerun.exit_code == 0, rerun.output
    assert "broken.csv" not in (out / "summary.csv").read_text()
    assert not (out / "broken").exists()


@pytest.mark.parametrize(
    ("address", "pattern"),
    [
        ("foo://x", r"--scheduler foo://x: not a scheduler address \(unknown address scheme"),
        ("not a url", r"--scheduler not a url: not a scheduler address"),
        ("tcp://127.0.0.1:1", r"--scheduler tcp://127.0.0.1:1: cannot connect \(Timed out"),
    ],
)
def test_bad_or_unreachable_scheduler_keeps_earlier_results(
    runs, tmp_path, monkeypatch, quick_plots, address, pattern
):
    pytest.importorskip("distributed")
    from slipcli import workers

    monkeypatch.setattr(workers, "CONNECT_TIMEOUT_S", 0.5)
    out = tmp_path / "o"
    run(runs, "--out", out)
    before = _digest(out)
    result = run(runs, "--out", out, "--force", "--scheduler", address)
    assert result.exit_code == 2
    assert re.search(pattern, result.output), result.output
    assert "internal error" not in result.output and _digest(out) == before


def test_stem_collisions_get_distinct_folders(tmp_path, quick_plots):
    root = tmp_path / "runs"
    (root / "terrain").mkdir(parents=True)
    _small_log(root / "dup.csv")
    pd.read_csv(root / "dup.csv").to_parquet(root / "dup.parquet")
    _small_log(root / "terrain.csv")  # its folder would be the folder of terrain/ below
    _small_log(root / "terrain" / "a.csv")
    _small_log(root / "solo.csv")
    result = run(root, "--out", tmp_path / "o", "--jobs", "1")
    assert result.exit_code == 0, result.output
    out = tmp_path / "o"
    for folder, log in (
        ("dup.csv", "dup.csv"),
        ("dup.parquet", "dup.parquet"),
        ("terrain.csv", "terrain.csv"),
        ("terrain/a", "terrain/a.csv"),
        ("solo", "solo.csv"),
    ):
        report = json.loads((out / folder / "report.json").read_text())
        assert report["log"] == str(root / log)


def test_earlier_outputs_are_never_read_as_logs(runs, tmp_path, quick_plots):
    """CI runs twice into folders under the runs: the second run sees the same logs."""
    (runs / "broken.csv").unlink()
    est = CliRunner().invoke(
        cli, ["estimate", str(runs / "paper.csv"), "--out", str(runs / "mine")]
    )
    assert est.exit_code == 0, est.output
    first = run(runs, "--out", runs / "results1")
    second = run(runs, "--out", runs / "results2", "--json")
    assert first.exit_code == 0 and second.exit_code == 0, second.output
    names = [r["run"] for r in json.loads(second.output)["runs"]]
    assert names == ["paper.csv", "paper_low.csv", "terrain_b/sg.csv.gz"]


def test_junit_escapes_control_characters(runs, tmp_path, quick_plots):
    (runs / "bad\x1b[31mname.csv").write_text("t,torque_l\n0,1\x07\n")
    junit = tmp_path / "j.xml"
    run(runs, "--out", tmp_path / "o", "--junit", junit)
    names = [c.get("name") for c in ElementTree.parse(junit).getroot().findall("testcase")]
    assert "bad\\x1b[31mname.csv [B]" in names


def test_junit_inside_the_output_folder_survives_force(runs, tmp_path, quick_plots):
    """The README's CI example: --out results --junit results/junit.xml, run again."""
    (runs / "broken.csv").unlink()
    out = tmp_path / "results"
    for extra in ([], ["--force"]):
        result = run(runs, "--out", out, "--junit", out / "junit.xml", *extra)
        assert result.exit_code == 0, result.output
        assert ElementTree.parse(out / "junit.xml").getroot().get("tests") == "3"


@pytest.mark.parametrize(
    ("value", "shown"), [('"abc"', "'abc'"), ("-1", "-1"), ("true", "True"), ("[1]", "[1]")]
)
def test_bad_baseline_value_is_a_named_error(runs, tmp_path, value, shown):
    baseline = tmp_path / "b.json"
    baseline.write_text(f'{{"runs": [{{"run": "paper.csv", "method": "B", "rmse_m": {value}}}]}}')
    result = run(runs, "--out", tmp_path / "o", "--baseline", baseline)
    assert result.exit_code == 2
    assert (
        f"run 'paper.csv' [B]: rmse_m is {shown}, expected a number >= 0 or null" in result.output
    )
    assert not (tmp_path / "o").exists()


def test_baseline_folder_and_bad_options_are_named_errors(runs, tmp_path):
    result = run(runs, "--out", tmp_path / "o", "--baseline", tmp_path)
    assert result.exit_code == 2 and "--baseline" in result.output
    assert "internal error" not in result.output
    for option, value, message in (
        ("--timeout", "0", "--timeout must be a number of seconds > 0, got 0"),
        ("--timeout", "nan", "--timeout must be a number of seconds > 0, got nan"),
        ("--tolerance", "nan", "--tolerance must be a number >= 0, got nan"),
    ):
        result = run(runs, "--out", tmp_path / "o", option, value)
        assert result.exit_code == 2 and message in result.output, result.output


def test_batch_output_never_holds_the_runs(runs, tmp_path):
    before = _digest(runs)
    for out, problem in ((runs, "is the input"), (tmp_path, "holds the input")):
        result = run(runs, "--out", out, "--force")
        assert result.exit_code == 2 and problem in result.output, result.output
    assert _digest(runs) == before


def test_file_name_that_is_not_utf8_is_escaped_in_every_summary(runs, tmp_path, quick_plots):
    """The batch's own files hold any name (the readers' handling of such names is theirs)."""
    shutil.copy(runs / "paper.csv", os.fsdecode(bytes(runs) + b"/caf\xe9.csv"))
    junit = tmp_path / "j.xml"
    result = run(runs, "--out", tmp_path / "o", "--junit", junit)
    assert result.exit_code == 1 and "wrote " in result.output  # broken.csv errors
    names = [c.get("name") for c in ElementTree.parse(junit).getroot().findall("testcase")]
    assert "caf\\udce9.csv [B]" in names
    assert "caf\\udce9.csv" in (tmp_path / "o" / "summary.csv").read_text()
    assert "caf\\udce9.csv" in (tmp_path / "o" / "summary.md").read_text()
    rows = json.loads((tmp_path / "o" / "summary.json").read_text())["runs"]
    assert len(rows) == 5 and rows[0]["run"] == "broken.csv"


def test_method_qualified_gates_apply_to_that_method_only():
    gate = parse_gate("kalman: rmse_m > 0.01")
    assert gate.method == "kalman" and gate.metric == "rmse_m"
    assert gate.failed({"method": "kalman", "rmse_m": 0.02})
    assert not gate.failed({"method": "B", "rmse_m": 0.02})  # B rows are not its business
    assert not gate.failed({"method": "kalman", "rmse_m": 0.005})
    with pytest.raises(ConfigError, match="unknown method 'kalmann'; methods are: A, B, kalman"):
        parse_gate("kalmann:rmse_m > 1")
