"""Hostile table input: the .csv.gz expansion bound (a small file cannot make slipcli read
gigabytes), damaged gzip, and `info` on a time column that is not numbers."""

from __future__ import annotations

import gzip
import resource

import numpy as np
import pytest

from slipcli.errors import LogFormatError
from slipcli.logs import open_log, table
from slipcli.logs.table import GZIP_MAX_RATIO, GZIP_MIN_LIMIT_BYTES
from slipcli.robot import Robot

HEADER = b"t,torque_l,torque_r,enc_l,enc_r\n"


def test_gzip_bomb_is_refused_with_the_limit(tmp_path, monkeypatch):
    path = tmp_path / "bomb.csv.gz"
    with gzip.open(path, "wb", compresslevel=9) as f:
        f.write(HEADER)
        row = b"0.001,0,0,0,0\n" * 100_000
        for _ in range(500):  # 700 MB of rows, about 1 MB compressed
            f.write(row)
    size = path.stat().st_size
    limit = max(GZIP_MAX_RATIO * size, GZIP_MIN_LIMIT_BYTES)
    assert limit < 700_000_000
    read = []
    original = table._BoundedGzip.readinto

    def counted(self, buffer):
        n = original(self, buffer)
        read.append(self._total)
        return n

    monkeypatch.setattr(table._BoundedGzip, "readinto", counted)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(
        LogFormatError,
        match=rf"bomb.csv.gz: expands to more than {limit / 1e6:.0f} MB, slipcli's limit for a"
        rf" .csv.gz \({GZIP_MAX_RATIO}x its size, at least 64 MB\)",
    ):
        open_log(path, Robot())
    assert limit - 8_000_000 < max(read) <= limit  # it stopped at the limit, not after 700 MB
    grown_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    assert grown_kb < 1_000_000  # well under a GB


def test_gzip_bomb_in_info(tmp_path):
    from slipcli.logs.info import log_info

    path = tmp_path / "bomb.csv.gz"
    with gzip.open(path, "wb", compresslevel=9) as f:
        f.write(HEADER + b"0.001,0,0,0,0\n" * 8_000_000)  # 112 MB of rows
    with pytest.raises(LogFormatError, match=r"^\S*bomb.csv.gz: expands to more than 64 MB"):
        log_info(path, Robot())


def test_ordinary_csv_gz_reads_as_before(tmp_path):
    t = np.arange(2000) * 1e-3
    rows = "\n".join(f"{x:.3f},{np.sin(x):.6f},{np.cos(x):.6f},{x:.6f},{x:.6f}" for x in t)
    path = tmp_path / "ok.csv.gz"
    path.write_bytes(gzip.compress(HEADER + rows.encode() + b"\n"))
    log = open_log(path, Robot())
    np.testing.assert_allclose(log.time_s, t, atol=1e-12)


def test_corrupt_gzip_is_a_named_error(tmp_path):
    path = tmp_path / "bad.csv.gz"
    data = bytearray(gzip.compress(HEADER + b"0,0,0,0,0\n" * 1000))
    data[30:40] = b"\xff" * 10
    path.write_bytes(bytes(data))
    from slipcli.logs.info import log_info

    for read in (open_log, log_info):
        with pytest.raises(LogFormatError, match=r"bad.csv.gz: not a readable gzip file \("):
            read(path, Robot())


def test_info_on_a_time_column_that_is_not_numbers(tmp_path):
    from slipcli.logs.info import log_info

    path = tmp_path / "bytes.csv"
    path.write_bytes(HEADER + b"0.0,0,0,0,0\n\xff\xfe,0,0,0,0\n0.002,0,0,0,0\n")
    with pytest.raises(LogFormatError, match=r"bytes.csv: column 't': not numbers \(binary\)"):
        log_info(path, Robot())


@pytest.mark.parametrize("name", ["paper.csv", "stop_and_go.csv.gz"])
def test_csv_is_hashed_while_read(name, tmp_path):
    """The report's input checksum comes from the one read of the file, whole file included
    (also bytes after the last row that the CSV parser never needs)."""
    import hashlib
    import shutil

    path = tmp_path / name
    shutil.copy(f"sample_logs/{name}", path)
    if name.endswith(".gz"):
        with open(path, "ab") as f:  # a trailing empty gzip member: still read to the end
            f.write(gzip.compress(b""))
    log = open_log(path, Robot())
    assert log.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert open_log("sample_logs/long.parquet", Robot()).sha256 is None  # hashed apart
