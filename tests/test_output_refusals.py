"""report.files refuses an output place with a one-line OutputError naming it, before
anything is written (one test per refusal); and JSON reports hold no NaN or numpy types."""

from __future__ import annotations

import json

import numpy as np
import pytest

from slipcli.errors import OutputError
from slipcli.report.files import check_target, to_json, write_table


def test_an_unknown_table_suffix_is_refused_before_writing(tmp_path):
    target = tmp_path / "run.txt"
    with pytest.raises(OutputError, match=r"run.txt: unknown table type; use one of .csv, "):
        write_table({"t": np.zeros(3)}, target)
    assert not target.exists()


def test_a_symbolic_link_to_a_file_is_refused(tmp_path):
    real = tmp_path / "real.csv"
    real.write_text("kept\n")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    with pytest.raises(OutputError, match=r"link.csv: is a symbolic link; give the real file"):
        check_target(link, True)
    assert real.read_text() == "kept\n"


def test_a_file_where_an_output_folder_goes_is_not_replaced_even_with_force(tmp_path):
    target = tmp_path / "out"
    target.write_text("mine\n")
    with pytest.raises(OutputError, match=r"out: exists and is not a folder; not replacing it"):
        check_target(target, True, folder=True)
    assert target.read_text() == "mine\n"


def test_an_output_under_a_file_is_refused(tmp_path):
    (tmp_path / "plain").write_text("")
    with pytest.raises(OutputError, match=r"x.csv: \S*plain is not a folder"):
        check_target(tmp_path / "plain" / "deeper" / "x.csv", False)


def test_json_reports_hold_null_for_nan_and_plain_numbers_for_numpy():
    report = {"a": np.float64("nan"), "b": [np.int64(3), np.float32(0.5)], "c": (float("inf"),)}
    assert json.loads(to_json(report)) == {"a": None, "b": [3, 0.5], "c": [None]}
