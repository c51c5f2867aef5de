"""Everyday use (issue 17) as a new user meets it: `info` in every time unit and format,
report tables with evo's statistics, readable plots, the batch summary, messages and exit
codes (the README's own checks are in test_readme.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from bagtools import write_ros2_mcap
from conftest import simulated
from test_rosbags import write_ros1_bag, write_sqlite_bag

from slipcli.logs.info import format_info, log_info
from slipcli.robot import Robot, load_robot

EPOCH_S = 1765000000  # 2025-12-06T05:46:40Z
START, END = "2025-12-06T05:46:40.000000Z", "2025-12-06T05:46:42.000000Z"
SCALE = {"s": 1, "ms": 10**3, "us": 10**6, "ns": 10**9}


@pytest.fixture(scope="module")
def two_seconds():
    return {k: v[:2001] for k, v in simulated(scenario="paper").items()}  # 2 s at 1 kHz


def _table(cols: dict, unit: str) -> pd.DataFrame:
    """The columns with an epoch time column in `unit` (integers below seconds, as loggers
    write them; seconds as floats)."""
    frame = pd.DataFrame(cols)
    if unit == "s":
        frame["t"] = EPOCH_S + frame["t"]
    else:
        frame["t"] = EPOCH_S * SCALE[unit] + np.round(frame["t"] * SCALE[unit]).astype(np.int64)
    return frame


def _robot_in(tmp_path, unit: str) -> Robot:
    path = tmp_path / f"robot_{unit}.yaml"
    path.write_text(f"log:\n  time_unit: {unit}\n")
    return load_robot(path)


@pytest.mark.parametrize("suffix", ["csv", "parquet"])
@pytest.mark.parametrize("unit", ["s", "ms", "us", "ns"])
def test_info_is_right_for_every_time_unit(tmp_path, two_seconds, unit, suffix):
    """#14: `info` on a log with time_unit ns once printed 'duration 302699862067 s'."""
    path = tmp_path / f"run.{suffix}"
    frame = _table(two_seconds, unit)
    frame.to_csv(path, index=False) if suffix == "csv" else frame.to_parquet(path, index=False)
    info = log_info(path, _robot_in(tmp_path, unit))
    assert info["duration_s"] == pytest.approx(2.0, abs=1e-9)
    # float64 epoch seconds resolve 238 ns: a 1 ms step is known to 2.4e-4 (integers: exact)
    assert info["rate_hz"] == pytest.approx(1000.0, rel=3e-4 if unit == "s" else 1e-9)
    assert (info["start_utc"], info["end_utc"]) == (START, END)
    assert info["note"] is None
    text = format_info(info)
    assert f"duration 2.000 s  (start {START}, end {END})" in text
    assert "sample rate 1000 Hz (median)" in text


@pytest.mark.parametrize("unit", ["ms", "us", "ns"])
def test_info_on_a_time_column_in_another_unit_says_which_key_to_set(tmp_path, two_seconds, unit):
    """The robot file says seconds (the default) but the column is in ms/us/ns: info still
    describes the file (an epoch in ns read as seconds once failed with 'Errno 75') and says
    what estimate's refusal says: set log.time_unit."""
    path = tmp_path / "run.csv"
    _table(two_seconds, unit).to_csv(path, index=False)
    info = log_info(path, Robot())
    hint = (
        f"the time column looks like {unit} (median step 1 ms): set log.time_unit: {unit} in"
        " the robot file (now s)"
    )
    assert info["note"] == hint
    assert info["start_utc"] is None  # not a date when read in the wrong unit
    assert f"  note: {hint}" in format_info(info).splitlines()


def test_info_hint_the_other_way_round(tmp_path, two_seconds):
    """Seconds in the file, ns in the robot file: a step of 1 ps is no logger's either."""
    path = tmp_path / "run.csv"
    _table(two_seconds, "s").to_csv(path, index=False)
    info = log_info(path, _robot_in(tmp_path, "ns"))
    assert info["note"].startswith("the time column looks like s (median step 1 ms)")


def test_info_of_a_slow_log_in_the_right_unit_has_no_hint(tmp_path, two_seconds):
    path = tmp_path / "run.csv"
    _table({k: v[::200] for k, v in two_seconds.items()}, "s").to_csv(path, index=False)
    info = log_info(path, Robot())
    assert info["rate_hz"] == pytest.approx(5.0) and info["note"] is None


@pytest.mark.parametrize("kind", ["mcap", "sqlite", "ros1"])
def test_info_of_bags_gives_epoch_stamps_as_dates(tmp_path, two_seconds, kind):
    """MCAP, ROS 2 sqlite3 and ROS 1 bags carry ns stamps: dates, whatever log.time_unit."""
    if kind == "mcap":
        path = write_ros2_mcap(tmp_path / "run.mcap", two_seconds, offset_ns=EPOCH_S * 10**9)
    else:
        shifted = {**two_seconds, "t": two_seconds["t"] + EPOCH_S}
        writer = write_sqlite_bag if kind == "sqlite" else write_ros1_bag
        path = writer(tmp_path / ("humble" if kind == "sqlite" else "run.bag"), shifted)
    for robot in (Robot(), _robot_in(tmp_path, "ms")):
        info = log_info(path, robot)
        assert info["duration_s"] == pytest.approx(2.0, abs=1e-6)
        assert (info["start_utc"], info["end_utc"]) == (START, END)
        assert f"(start {START}, end {END})" in format_info(info)


# ---- report.md: evo's six statistics for every error, and where the numbers came from --


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """Estimation B on paper.csv with truth and every 3rd VO pose withheld: every block."""
    import shutil

    from conftest import SAMPLE_LOGS

    from slipcli.pipeline import run_estimate

    root = tmp_path_factory.mktemp("paper")
    shutil.copy(SAMPLE_LOGS / "paper.csv", root / "paper.csv")
    with pytest.MonkeyPatch.context() as mp:
        _record_figures(mp)
        result = run_estimate(root / "paper.csv", out_dir=root / "out", holdout_vo=3)
    return root, result


SAVED: dict[str, list[tuple[str, float]]] = {}  # PNG name -> (text, size in px) as written
AXES: dict[str, dict] = {}  # PNG name -> y label -> (y limits, line label -> marker, face, z)


def _record_figures(mp) -> None:
    """Wrap Figure.savefig to note every visible text's size in pixels at the written dpi."""
    from matplotlib.figure import Figure
    from matplotlib.text import Text

    original = Figure.savefig

    def savefig(fig, path, *args, dpi=None, **kwargs):
        fig.canvas.draw()  # legends and ticks exist once drawn
        texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
        SAVED[Path(path).name] = [(t.get_text(), t.get_fontsize() * dpi / 72) for t in texts]
        AXES[Path(path).name] = {
            ax.get_ylabel(): (
                ax.get_ylim(),
                {
                    ln.get_label(): (ln.get_marker(), ln.get_markerfacecolor(), ln.get_zorder())
                    for ln in ax.lines
                },  # fmt: skip
            )
            for ax in fig.axes
        }
        return original(fig, path, *args, dpi=dpi, **kwargs)

    mp.setattr(Figure, "savefig", savefig)


def _md_table(md: str, heading: str) -> tuple[list[str], dict[str, list[str]]]:
    """The header and rows (by first cell) of the first table after `## heading`."""
    lines = md[md.index(f"## {heading}") :].splitlines()
    cut = next(i for i, line in enumerate(lines[1:]) if line.startswith("|"))
    rows = []
    for line in lines[1 + cut :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows[0], {r[0]: r[1:] for r in rows[2:]}


BLOCK_TITLES = {
    "position": ("Position error vs truth", "m"),
    "holdout": ("Position error at withheld VO poses", "m"),
    "velocity": ("Velocity error vs truth", "mps"),
    "vo_intervals": ("Drift between consecutive VO poses", "m"),
}


def test_report_md_shows_evos_six_statistics_for_every_error(paper_run):

    from slipcli.report.markdown import fmt

    root, _ = paper_run
    report = json.loads((root / "out" / "report.json").read_text())
    md = (root / "out" / "report.md").read_text()
    stats = ["rmse", "mean", "median", "std", "min", "max"]
    for key, (title, unit) in BLOCK_TITLES.items():
        head, rows = _md_table(md, title)
        assert head[1:7] == stats, (key, head)
        assert len(rows) == len(report[key]["tracks"])
        for name, values in report[key]["tracks"].items():
            label = "estimate (B)" if name == "estimate" else name
            assert rows[label][:6] == [fmt(values[f"{s}_{unit}"]) for s in stats], (key, name)
    head, rows = _md_table(md, "Slip ratio error vs truth")
    assert head == ["wheel", *stats]
    for side in ("left", "right"):
        assert rows[side] == [fmt(report["slip"][side][f"{s}_ratio"]) for s in stats]


def test_report_md_names_version_date_input_checksum_and_robot_file(paper_run):
    import hashlib

    root, _ = paper_run
    report = json.loads((root / "out" / "report.json").read_text())
    digest = hashlib.sha256((root / "paper.csv").read_bytes()).hexdigest()
    assert report["input_sha256"] == digest
    head = (root / "out" / "report.md").read_text().split("\n## ")[0].splitlines()
    assert f"- slipcli {report['slipcli_version']}, {report['created_utc']}" in head
    assert f"- input SHA-256: {digest}" in head
    assert "- robot file: <built-in>" in head


# ---- plots: readable at the size they are written -----------------------------------------

MIN_TEXT_PX = 10  # 8 pt at the 90 dpi the PNGs are written at; legends were 7 pt (8.75 px)


def _assert_readable(name: str) -> None:
    small = [(text, round(px, 2)) for text, px in SAVED[name] if px < MIN_TEXT_PX]
    assert SAVED[name] and not small, (name, small)


def test_overview_text_is_readable_and_the_off_scale_note_sits_over_the_line(paper_run):
    from PIL import Image

    root, _ = paper_run
    _assert_readable("overview.png")
    texts = [text for text, _ in SAVED["overview.png"]]
    assert any(t.startswith("wheel odometry off scale (max |error| ") for t in texts)
    assert Image.open(root / "out" / "overview.png").size == (810, 1080)


def test_overview_error_panel_is_scaled_to_the_estimate_and_vo_markers_sit_under_it(paper_run):
    """#17 item 6: wheel odometry's error flattened the estimate's to a line; VO dots hid it."""

    root, _ = paper_run
    tracks = json.loads((root / "out" / "report.json").read_text())["position"]["tracks"]
    ylim, _ = AXES["overview.png"]["position error [m]"]
    assert ylim[1] == pytest.approx(1.3 * tracks["estimate"]["max_m"], rel=1e-6)
    assert tracks["wheel_odometry"]["max_m"] > 3 * tracks["estimate"]["max_m"]  # off the panel
    _, lines = AXES["overview.png"]["position [m]"]
    marker, face, z = lines["VO"]
    assert (marker, face) == ("o", "none") and z < lines["estimate"][2]


def test_path_tune_and_summary_figures_are_readable(paper_run, tmp_path, monkeypatch):
    from types import SimpleNamespace

    from slipcli.report.plots import path_figure, summary_figure, tune_figure

    _record_figures(monkeypatch)
    _, result = paper_run
    est = result.estimate
    path_figure(est, result.aligned, None, (est.x_wo_m, 0 * est.x_wo_m), tmp_path / "path.png")
    _assert_readable("path.png")
    fit = SimpleNamespace(
        names=("fdr_n", "speed_coeff_ns_per_m"),
        params=np.array([16.0, 10.0]),
        low=np.array([15.9, 9.6]),
        high=np.array([16.1, 10.4]),
    )
    grid = (np.linspace(15, 17, 9), np.linspace(8, 12, 7))
    surface = (fit.names, grid, np.add.outer(grid[1] - 10, grid[0] - 16) ** 2 + 0.01)
    errors = [(est.time_s, est.x_m - est.x_wo_m, "run.csv")]
    tune_figure(surface, fit, errors, tmp_path / "tune.png")
    _assert_readable("tune.png")
    row = {"run": "run.csv", "method": "B", "rmse_m": 0.007, "baseline_rmse_m": 0.017}
    rows = [row, {**row, "method": "A", "rmse_m": 0.02, "wo_rmse_m": 0.16}]
    summary_figure(rows, tmp_path / "summary.png")
    _assert_readable("summary.png")


# ---- batch: which robot file each run used, in every rendering ---------------------------


def test_batch_shows_each_runs_robot_file_on_screen_and_in_summary_md(tmp_path):
    import shutil

    from click.testing import CliRunner
    from conftest import SAMPLE_LOGS

    from slipcli.cli import cli

    root = tmp_path / "runs"
    (root / "sub").mkdir(parents=True)
    shutil.copy(SAMPLE_LOGS / "paper.csv", root / "a.csv")
    shutil.copy(SAMPLE_LOGS / "paper.csv", root / "sub" / "b.csv")
    (root / "sub" / "robot.yaml").write_text("robot:\n  driving_resistance_n: 15\n")
    given = tmp_path / "given.yaml"
    given.write_text("robot:\n  driving_resistance_n: 16\n")
    out = tmp_path / "out"
    args = ["batch", str(root), "--robot", str(given), "--out", str(out), "--method", "A"]
    result = CliRunner().invoke(cli, [*args, "--jobs", "1"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    i = lines.index("robot files:")
    assert lines[i + 1 : i + 3] == [
        f"  {given}: a.csv",
        f"  {root / 'sub' / 'robot.yaml'}: sub/b.csv",
    ]
    assert "summary.png" in lines[-1]
    md = (out / "summary.md").read_text().splitlines()
    head = [c.strip() for c in md[2].strip("|").split("|")]
    assert head[-3:] == ["health_findings", "health", "robot_file"]
    rows = {line.split("|")[1].strip(): line.split("|")[-2].strip() for line in md[4:8]}
    assert rows["a.csv"] == str(given)
    assert rows["sub/b.csv"] == str(root / "sub" / "robot.yaml")
    (root / "sub" / "robot.yaml").unlink()
    bare = CliRunner().invoke(cli, ["batch", str(root / "sub"), "--out", str(tmp_path / "o2")])
    assert "robot file: <built-in> (every run)" in bare.output.splitlines()


# ---- batch aggregates: per method, signed errors by magnitude ----------------------------


def test_batch_aggregates_keep_methods_apart_and_signs_from_cancelling():
    from slipcli.batch.summary import METRICS, aggregates

    def row(run, method, rmse, final, improvement):
        base = {m: None for m in METRICS}
        return {**base, "run": run, "method": method, "status": "ok", "rmse_m": rmse,
                "final_error_m": final, "improvement": improvement}  # fmt: skip

    rows = [row("a", "A", 0.2, -0.3, 2.0), row("b", "A", 0.4, 0.1, 4.0),
            row("a", "B", 0.01, 0.02, 1.5), row("b", "B", 0.03, -0.02, 1.1)]  # fmt: skip
    aggs = {(a["run"], a["method"]): a for a in aggregates(rows)}
    assert aggs["mean", "A"]["rmse_m"] == pytest.approx(0.3)  # A rows with A rows only
    assert aggs["mean", "B"]["rmse_m"] == pytest.approx(0.02)
    assert aggs["mean", "A"]["final_error_m"] == pytest.approx(0.2)  # |-0.3|, |0.1|: not -0.1
    assert aggs["mean", "B"]["final_error_m"] == pytest.approx(0.02)  # not 0
    assert aggs["worst", "A"]["final_error_m"] == pytest.approx(0.3)
    assert aggs["worst", "B"]["improvement"] == pytest.approx(1.1)  # worst is the smallest
    assert aggs["median", "A"]["improvement"] == pytest.approx(3.0)


def test_top_level_help_lines_are_not_cut_at_an_abbreviation():
    from click.testing import CliRunner

    from slipcli.cli import cli

    for group in ([], ["robot"]):
        out = CliRunner().invoke(cli, [*group, "--help"]).output
        commands = out.split("Commands:\n", 1)[1].splitlines()
        for line in commands:
            assert not line.rstrip().endswith(("e.g.", "eqs.", "i.e.", "vs.")), line


@pytest.mark.parametrize(
    "command", [["estimate"], ["info"], ["tune-fdr"], ["estimate", "--method", "A"]]
)
def test_a_missing_log_is_a_usage_error_for_every_command(tmp_path, command):
    """#17 item 7: a missing log exited 1; `info` still did after estimate was fixed."""
    from click.testing import CliRunner

    from slipcli.cli import cli

    missing = tmp_path / "missing.csv"
    result = CliRunner().invoke(cli, [*command, str(missing)])
    assert result.exit_code == 2
    assert result.output == f"Error: {missing}: no such file\n"


def test_summary_without_truth_says_position_is_not_scored_and_how_to_score_it():
    from slipcli.report.markdown import summary_text

    report = {"method": "B", "log": "run.csv", "duration_s": 14.0, "samples": 14001,
              "distance_m": 1.69, "fdr": {"initial_n": 16.0, "final_n": 16.0}}  # fmt: skip
    text = summary_text(report).splitlines()
    assert "  position not scored: no truth in the log (--holdout-vo K scores every track at" \
        " withheld VO poses)" in text  # fmt: skip
    scored = summary_text({**report, "position": {"reference": "truth", "tracks": {}}})
    assert "position not scored" not in scored


@pytest.mark.parametrize("args", [["--help"], ["estimate", "--help"], ["batch", "--help"]])
def test_help_loads_no_heavy_module(args):
    """#17 item 3: `--help` took 1.3 s and 208 MB importing numba, matplotlib and pandas."""
    from test_exports import HEAVY, _imported

    out, modules = _imported({}, *args)
    assert "Usage: " in out
    assert not modules & HEAVY, modules & HEAVY


# ---- --mcap-out-with-input on a bag it cannot copy; what estimate says it wrote ----------


@pytest.mark.parametrize("kind", ["sqlite", "ros1"])
def test_mcap_out_with_input_of_a_rosbag_names_the_command_that_converts_it(
    tmp_path, two_seconds, kind
):
    """It said 'ROS 2 bag without .mcap files ...; record with -s mcap or convert it' for a
    sqlite3 bag (the issue's complaint: 'convert it', with no command), after estimating."""
    from slipcli.errors import ConfigError
    from slipcli.pipeline import run_estimate

    if kind == "sqlite":
        bag = write_sqlite_bag(tmp_path / "humble", two_seconds)
        what = "this ROS 2 bag is stored in sqlite3"
        dst = "humble_mcap"
    else:
        bag = write_ros1_bag(tmp_path / "run.bag", two_seconds)
        what = "this log is a ROS bag"
        dst = "run_mcap"
    with pytest.raises(ConfigError, match=what) as info:
        run_estimate(
            bag, out_dir=tmp_path / "o", mcap_out=tmp_path / "r.mcap", mcap_with_input=True
        )
    assert str(info.value).endswith(
        f"(copy it to MCAP first: rosbags-convert --src {bag} --dst {dst} --dst-storage mcap)"
    )
    assert not (tmp_path / "o").exists() and not (tmp_path / "r.mcap").exists()


def test_estimate_says_where_every_output_went(tmp_path):
    import shutil

    from click.testing import CliRunner
    from conftest import SAMPLE_LOGS

    from slipcli.cli import cli

    shutil.copy(SAMPLE_LOGS / "paper.csv", tmp_path / "paper.csv")
    args = ["estimate", str(tmp_path / "paper.csv"), "--out", str(tmp_path / "o")]
    extra = ["--mcap-out", str(tmp_path / "r.mcap"), "--tum", str(tmp_path / "e.tum")]
    result = CliRunner().invoke(cli, [*args, *extra, "--tum-all", str(tmp_path / "tum")])
    assert result.exit_code == 0, result.output
    assert result.output.splitlines()[-1] == (
        f"  wrote {tmp_path / 'o'}/ (overview.png, report.json, report.md, trajectory.csv)"
        f" and {tmp_path / 'r.mcap'}, {tmp_path / 'e.tum'}, {tmp_path / 'tum'}/"
    )


def test_simulate_a_planar_scenario_to_mcap_scores_it_in_2d(tmp_path):
    """Its truth topic carries the planar pose (it once held x alone, which estimate scored
    as the distance along the path: every track 7 m off on a figure 8)."""
    import json

    from click.testing import CliRunner

    from slipcli.cli import cli

    out = tmp_path / "run.mcap"
    result = CliRunner().invoke(cli, ["simulate", str(out), "--scenario", "figure8"])
    assert result.exit_code == 0, result.output
    result = CliRunner().invoke(cli, ["estimate", str(out), "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    rmse = report["position"]["tracks"]["estimate"]["rmse_m"]
    assert rmse < 0.05  # B on a figure 8 (measured 9 mm; 7 m when truth held x alone)
