"""Branches issue 18 point 6 found no test for: `slipcli info` on every table type, on an
MCAP file without chunks, and `atomic_file`'s clean-up when its block fails."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import simulated
from test_mcap_integrity import _bag_with_payloads, _cdr_joint_payloads

from slipcli.cli import cli
from slipcli.errors import OutputError
from slipcli.logs.info import format_info, log_info
from slipcli.report.files import atomic_file, write_table
from slipcli.robot import Robot


@pytest.fixture(scope="module")
def cols():
    full = simulated(scenario="paper", seed=2)
    return {k: v[:2001] for k, v in full.items()}  # 2 s at 1 kHz, VO at 10 Hz


@pytest.mark.parametrize("suffix", [".csv", ".csv.gz", ".parquet", ".pq"])
def test_info_on_every_table_type(tmp_path, cols, suffix):
    path = tmp_path / f"run{suffix}"
    write_table(cols, path)
    info = log_info(path, Robot())
    assert info["rows"] == 2001
    assert info["duration_s"] == pytest.approx(2.0, abs=1e-9)
    assert info["rate_hz"] == pytest.approx(1000.0, rel=1e-6)
    assert set(cols) <= set(info["columns"])
    result = CliRunner().invoke(cli, ["info", str(path)])
    assert result.exit_code == 0, result.output
    assert f"run{suffix}" in result.output and "2001" in result.output


def test_info_on_an_mcap_without_chunks_names_the_joints(tmp_path, cols):
    """An unchunked file has no chunk index: its joint names come from its records."""
    payloads = _cdr_joint_payloads(cols, 300)
    for chunked in (True, False):
        path = _bag_with_payloads(tmp_path / f"{chunked}.mcap", payloads, chunked=chunked)
        info = log_info(path, Robot())
        assert info["topics"]["/joint_states"]["count"] == 300
        assert info["duration_s"] == pytest.approx(0.299, abs=1e-9)
        assert info["joint_names"] == ["left_wheel_joint", "right_wheel_joint"], chunked
        assert "joints: left_wheel_joint, right_wheel_joint" in format_info(info)


def test_atomic_file_leaves_the_target_and_no_temporary_when_its_block_fails(tmp_path):
    target = tmp_path / "out" / "table.csv.gz"
    with pytest.raises(ZeroDivisionError), atomic_file(target) as part:
        assert part.name.endswith(".csv.gz") and part.parent == target.parent
        part.write_text("half written")
        _ = 1 / 0
    assert not tmp_path.joinpath("out").exists()  # the parent it made is gone again
    target.parent.mkdir()
    target.write_text("earlier")
    with pytest.raises(KeyboardInterrupt), atomic_file(target, force=True) as part:
        part.write_text("half written")
        raise KeyboardInterrupt
    assert target.read_text() == "earlier"
    assert sorted(p.name for p in target.parent.iterdir()) == ["table.csv.gz"]
    with pytest.raises(OutputError, match="already exists"), atomic_file(target):
        pass
    with atomic_file(target, force=True) as part:
        part.write_text("new")
    assert target.read_text() == "new"
    assert sorted(p.name for p in target.parent.iterdir()) == ["table.csv.gz"]


def test_info_columns_are_read_without_loading_the_table(tmp_path, cols):
    """Parquet info reads the schema from the footer: the column list is the file's."""
    path = tmp_path / "run.parquet"
    write_table({**cols, "extra_col": np.zeros(2001)}, path)
    assert "extra_col" in log_info(path, Robot())["columns"]


# --- batch --fail-if and --baseline: one test per bad input ------------------------------


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("rmse_m > 1.2.3", r"--fail-if 'rmse_m > 1.2.3': '1.2.3' is not a number"),
        ("rmse_m >> 1", r"--fail-if 'rmse_m >> 1': expected \[METHOD:\]METRIC OP NUMBER"),
        ("C:rmse_m > 1", r"--fail-if 'C:rmse_m > 1': unknown method 'C'"),
    ],
)
def test_bad_gate_is_refused_with_its_text(text, message):
    from slipcli.batch.gates import parse_gate
    from slipcli.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        parse_gate(text)


def test_gate_compares_the_number_of_its_method_only():
    from slipcli.batch.gates import parse_gate

    gate = parse_gate(" kalman:improvement < 2 ")
    assert gate.failed({"method": "kalman", "improvement": 1.5})
    assert not gate.failed({"method": "kalman", "improvement": 2.5})
    assert not gate.failed({"method": "A", "improvement": 1.5})
    assert gate.failed({"method": "kalman", "improvement": None})  # missing: fails


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, r"--baseline .*missing.json: no such file$"),
        ("{not json", r"--baseline .*summary.json: not a slipcli summary.json$"),
        ('{"runs": [{"run": "a"}]}', r"--baseline .*summary.json: not a slipcli summary.json$"),
    ],
)
def test_bad_baseline_is_refused_with_its_path(tmp_path, content, message):
    from slipcli.batch.gates import load_baseline
    from slipcli.errors import ConfigError

    path = tmp_path / ("missing.json" if content is None else "summary.json")
    if content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError, match=message):
        load_baseline(path)
