"""Fuzz the log readers, `info` and the estimator: mutated CSV, CSV.gz, Parquet and MCAP
(zstd and uncompressed chunks) bytes must end in an estimate or a SlipError, never another
exception, a hang or runaway memory; and an MCAP read without warnings must give exactly
the seed's numbers (a damaged file that reads as if it were intact is a silently wrong
result).

Each case runs in a forked child with an address-space limit (RLIMIT_AS, 1 GiB above the
parent's) and a wall-clock timeout; a child that runs out of either is a failure.

Run: python bench/fuzz_readers.py [--seconds 60] [--seed 0] [--timeout 10] [--memory-gb 1]
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import gzip
import io
import multiprocessing
import resource
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from bagtools import write_ros2_mcap  # noqa: E402
from mcap.writer import CompressionType  # noqa: E402

from slipcli.errors import SlipError  # noqa: E402
from slipcli.estimation.run import estimate  # noqa: E402
from slipcli.logs import open_log  # noqa: E402
from slipcli.logs.align import align  # noqa: E402
from slipcli.logs.info import log_info  # noqa: E402
from slipcli.robot import Robot  # noqa: E402
from slipcli.sim.ros2_log import imu_msg  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "sample_logs" / "paper.csv"
KEEP = Path(tempfile.gettempdir()) / "slipcli-fuzz-failures"  # one input per kind of failure


def seeds() -> dict[str, bytes]:
    frame = pd.read_csv(SAMPLE).iloc[5000:5400]
    csv = frame.to_csv(index=False).encode()
    parquet = io.BytesIO()
    frame.to_parquet(parquet)
    columns = {c: frame[c].to_numpy() for c in frame.columns}
    out = {".csv": csv, ".csv.gz": gzip.compress(csv), ".parquet": parquet.getvalue()}
    with tempfile.TemporaryDirectory() as tmp:
        for name, compression in (("zstd", CompressionType.ZSTD), ("raw", CompressionType.NONE)):
            path = Path(tmp) / f"seed.{name}.mcap"
            write_ros2_mcap(
                path, columns, compression=compression, chunk_size=8 * 1024, imu_msgs=_imu
            )
            out[f".{name}.mcap"] = path.read_bytes()
    return out


def _imu(t: float, cols: dict, k: int) -> dict:
    """An Imu message per sample (gyro and accelerometer; every 7th gyro-only)."""
    accel = None if k % 7 == 0 else float(cols["torque_l"][k]) * 10
    return imu_msg(int(round(t * 1e9)), accel, 0.01 * float(cols["torque_r"][k]))


def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    raw = bytearray(data)
    for _ in range(int(rng.integers(1, 10))):
        if not raw:
            break
        pos = int(rng.integers(0, len(raw)))
        action = rng.integers(0, 5)
        if action == 0:
            raw[pos] = int(rng.integers(0, 256))
        elif action == 1:
            del raw[pos:]
        elif action == 2:
            raw[pos:pos] = rng.choice([b",", b"\n", b"nan", b"-1e308", b"inf", b'"', b"\x00"])
        elif action == 3:
            del raw[pos : pos + int(rng.integers(1, 50))]
        else:  # one bit: the smallest damage, which looks most like an intact file
            raw[pos] ^= 1 << int(rng.integers(0, 8))
    return bytes(raw)


def _numbers(log) -> tuple[np.ndarray, ...]:
    imu = () if log.imu is None else (log.imu.time_s, log.imu.accel_x_mps2, log.imu.gyro_z_rad_s)
    return (log.time_s, log.torque_l_nm, log.torque_r_nm, log.angle_l_rad, log.angle_r_rad, *imu)


def run_case(path: Path, reference: tuple | None, limit_bytes: int, conn) -> None:
    """In the child: read and estimate `path`, send (outcome, detail) back."""
    resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))
    robot = Robot()
    try:
        with contextlib.suppress(SlipError):  # `slipcli info` must fail as cleanly
            log_info(path, robot)
        log = open_log(path, robot)
        if reference is not None and not log.warnings:
            got = _numbers(log)
            same = len(got) == len(reference) and all(
                a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
                for a, b in zip(got, reference, strict=True)
            )
            if not same:
                conn.send(("wrong", "read without warnings, but the numbers differ"))
                return
        est = estimate(align(log, robot), robot)
        outcome = "estimated" if np.all(np.isfinite(est.x_m)) else "non-finite"
        conn.send((outcome, ""))
    except SlipError:
        conn.send(("slip_error", ""))
    except MemoryError:
        conn.send(("memory", "MemoryError under the address-space limit"))
    except Exception as exc:  # noqa: BLE001 (the fuzz target: anything but a SlipError is a bug)
        where = [f for f in traceback.extract_tb(exc.__traceback__) if "slipcli" in f.filename]
        spot = f"{where[-1].filename.split('slipcli/')[-1]}:{where[-1].lineno}" if where else "?"
        conn.send(("crash", f"{type(exc).__name__} at {spot}: {str(exc)[:80]}"))


def _vm_size_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize in /proc/self/status")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=10.0)
    parser.add_argument("--memory-gb", type=float, default=1.0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    base = seeds()
    ctx = multiprocessing.get_context("fork")
    counts = collections.Counter()
    failures: collections.Counter[str] = collections.Counter()
    examples: dict[str, str] = {}
    slowest = 0.0
    deadline = time.monotonic() + args.seconds
    with tempfile.TemporaryDirectory() as tmp:
        references = {}
        robot = Robot()
        for suffix in base:
            if suffix.endswith(".mcap"):
                (Path(tmp) / f"seed{suffix}").write_bytes(base[suffix])
                references[suffix] = _numbers(open_log(Path(tmp) / f"seed{suffix}", robot))
        estimate(align(open_log(Path(tmp) / "seed.raw.mcap", robot), robot), robot)  # compile
        limit = _vm_size_bytes() + int(args.memory_gb * 2**30)
        while time.monotonic() < deadline:
            suffix = str(rng.choice(list(base)))
            path = Path(tmp) / f"fuzz{suffix}"
            path.write_bytes(mutate(base[suffix], rng))
            counts["tried"] += 1
            receive, send = ctx.Pipe(duplex=False)
            child = ctx.Process(target=run_case, args=(path, references.get(suffix), limit, send))
            start = time.monotonic()
            child.start()
            send.close()
            outcome, detail = "hang", f"no answer within {args.timeout:g} s"
            if receive.poll(args.timeout):
                try:
                    outcome, detail = receive.recv()
                except EOFError:
                    outcome, detail = "died", "the child died without an answer"
            child.join(1.0)
            if child.is_alive():
                child.kill()
                child.join()
            if outcome not in ("hang", "died") and child.exitcode not in (0, None):
                outcome, detail = "died", f"exit code {child.exitcode}"
            receive.close()
            slowest = max(slowest, time.monotonic() - start)
            counts[outcome] += 1
            if outcome not in ("estimated", "slip_error"):
                key = f"{outcome} {suffix}: {detail.split(':')[0]}"
                failures[key] += 1
                if key not in examples:
                    examples[key] = detail
                    KEEP.mkdir(exist_ok=True)
                    (KEEP / f"failure-{len(examples)}{suffix}").write_bytes(path.read_bytes())
    print(", ".join(f"{k}: {v}" for k, v in counts.items()))
    print(
        f"slowest case {slowest:.2f} s (limit {args.timeout:g} s); memory limit"
        f" {args.memory_gb:g} GiB above the parent's address space"
    )
    if examples:
        print(f"  an input of each kind is in {KEEP}/")
    for what, count in failures.most_common(10):
        print(f"  {count:6d}  {what} (e.g. {examples[what]})")


if __name__ == "__main__":
    main()
