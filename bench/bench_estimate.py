"""Benchmark of issue 3: estimator core throughput (A and B), ratio to the literal
reference, and `slipcli estimate` end to end on a one-hour 1 kHz CSV (time, peak memory).

Run: python bench/bench_estimate.py [--repeat 5] [--skip-e2e]
Prints medians; the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hour_log import hour_columns, hour_csv, time_estimate  # noqa: E402

from slipcli.estimation.run import Method, build_problem  # noqa: E402
from slipcli.estimation.sre import integrate_fast, integrate_reference  # noqa: E402
from slipcli.logs.align import align  # noqa: E402
from slipcli.logs.convert import log_from_columns  # noqa: E402
from slipcli.robot import Robot  # noqa: E402


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--skip-e2e", action="store_true")
    args = parser.parse_args()
    robot = Robot()
    cols = hour_columns()
    aligned = align(log_from_columns("hour", robot, cols), robot)
    n = aligned.n
    print(
        f"log: {n} samples ({n / 1000 / 3600:.2f} h at 1 kHz), "
        f"{int(aligned.vo.time_s.size)} VO poses"
    )
    short = align(
        log_from_columns("short", robot, {k: v[:120_001] for k, v in cols.items()}), robot
    )
    for method in (Method.A, Method.B):
        observer = _median_time(lambda m=method: build_problem(aligned, robot, m), args.repeat)
        problem = build_problem(aligned, robot, method)[0]
        integrator = _median_time(lambda p=problem: integrate_fast(p), args.repeat)
        # The literal reference runs on the first 120 s of the same arrays (it is slow).
        problem_short = build_problem(short, robot, method)[0]
        fast_short = _median_time(lambda p=problem_short: integrate_fast(p), args.repeat)
        ref_short = _median_time(lambda p=problem_short: integrate_reference(p), 1)
        total = observer + integrator
        print(
            f"Estimation {method.value}: SRE{'+ISO' if method is Method.B else ''} integrator"
            f" {n / integrator / 1e6:.1f} M samples/s ({integrator:.3f} s);"
            f" observer (both wheels) {n / observer / 1e6:.1f} M/s ({observer:.3f} s);"
            f" core total {n / total / 1e6:.1f} M/s ({total:.3f} s for 1 h)"
        )
        print(
            f"  literal reference on 120 s: {short.n / ref_short / 1e3:.0f} k samples/s;"
            f" fast path {short.n / fast_short / 1e6:.1f} M/s there: {ref_short / fast_short:.0f}x"
        )
    if args.skip_e2e:
        return
    with tempfile.TemporaryDirectory() as tmp:
        csv = hour_csv(Path(tmp) / "hour.csv")
        print(f"CSV: {csv.stat().st_size / 1e6:.0f} MB")
        print(
            "slipcli estimate end to end on the 1 h CSV: "
            + time_estimate(csv, Path(tmp), max(1, min(args.repeat, 3)))
        )


if __name__ == "__main__":
    main()
