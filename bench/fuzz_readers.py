"""Fuzz the log readers and the estimator: mutated CSV, CSV.gz, Parquet and MCAP bytes must end in
an estimate or a SlipError, never another exception. Prints the count of inputs tried.

Run: python bench/fuzz_readers.py [--seconds 60] [--seed 0]
"""

from __future__ import annotations

import argparse
import collections
import gzip
import io
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
import pandas as pd

from slipcli.errors import SlipError
from slipcli.estimation.run import estimate
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.report.export import write_log_mcap
from slipcli.robot import Robot

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "paper.csv"


def seeds() -> dict[str, bytes]:
    frame = pd.read_csv(SAMPLE).iloc[5000:5400]
    csv = frame.to_csv(index=False).encode()
    parquet = io.BytesIO()
    frame.to_parquet(parquet)
    columns = {c: frame[c].to_numpy() for c in frame.columns}
    with tempfile.TemporaryDirectory() as tmp:
        write_log_mcap(columns, Path(tmp) / "seed.mcap", gear_ratio=31.0)
        mcap = (Path(tmp) / "seed.mcap").read_bytes()
    return {
        ".csv": csv,
        ".csv.gz": gzip.compress(csv),
        ".parquet": parquet.getvalue(),
        ".mcap": mcap,
    }


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    raw = bytearray(data)
    for _ in range(int(rng.integers(1, 10))):
        if not raw:
            break
        pos = int(rng.integers(0, len(raw)))
        action = rng.integers(0, 4)
        if action == 0:
            raw[pos] = int(rng.integers(0, 256))
        elif action == 1:
            del raw[pos:]
        elif action == 2:
            raw[pos:pos] = rng.choice([b",", b"\n", b"nan", b"-1e308", b"inf", b'"', b"\x00"])
        else:
            del raw[pos : pos + int(rng.integers(1, 50))]
    return bytes(raw)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    base = seeds()
    counts = {"tried": 0, "estimated": 0, "slip_error": 0, "crash": 0}
    crashes: collections.Counter[str] = collections.Counter()
    examples: dict[str, str] = {}
    robot = Robot()
    deadline = time.monotonic() + args.seconds
    with tempfile.TemporaryDirectory() as tmp:
        while time.monotonic() < deadline:
            suffix = str(rng.choice(list(base)))
            path = Path(tmp) / f"fuzz{suffix}"
            path.write_bytes(mutate(base[suffix], rng))
            counts["tried"] += 1
            try:
                est = estimate(align(open_log(path, robot), robot), robot)
                assert np.all(np.isfinite(est.x_m)), "non-finite estimate"
                counts["estimated"] += 1
            except SlipError:
                counts["slip_error"] += 1
            except Exception as exc:
                counts["crash"] += 1
                where = [
                    f for f in traceback.extract_tb(exc.__traceback__) if "slipcli" in f.filename
                ]
                spot = (
                    f"{where[-1].filename.split('slipcli/')[-1]}:{where[-1].lineno}"
                    if where
                    else "?"
                )
                key = f"{type(exc).__name__} at {spot}"
                crashes[key] += 1
                examples.setdefault(key, str(exc)[:80])
    print(", ".join(f"{k}: {v}" for k, v in counts.items()))
    for what, count in crashes.most_common(10):
        print(f"  {count:6d}  {what} (e.g. {examples[what]})")


if __name__ == "__main__":
    main()
