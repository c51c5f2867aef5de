"""Benchmark of issue 6: `slipcli batch` throughput with --jobs 2 against --jobs 1 on 20
one-minute logs (simulated once into a temporary folder), and of issue 16: the cost per run
of the worker machinery (timeouts, dead-worker detection) on empty tasks.

Run: python bench/bench_batch.py [--runs 20] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from slipcli import workers
from slipcli.batch import run_batch
from slipcli.pipeline import SimulateOptions, run_simulate


def _empty(task: int) -> dict:
    return {"task": task}


def worker_overhead_ms(tasks: int = 200, repeat: int = 3) -> list[float]:
    """Milliseconds per task of `workers.run_local` on tasks that do nothing (2 at a time)."""
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        rows = workers.run_local(_empty, list(range(tasks)), 2, 5.0, lambda t, m: {"error": m})
        walls.append((time.perf_counter() - start) / tasks * 1e3)
        assert [r["task"] for r in rows] == list(range(tasks))
    return walls


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    overhead = worker_overhead_ms()
    print(
        f"worker machinery: median {statistics.median(overhead):.2f} ms per run"
        f" ({', '.join(f'{w:.1f}' for w in overhead)})"
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "runs"
        folder.mkdir()
        for i in range(args.runs):
            opts = SimulateOptions(scenario="long", seed=i, duration_s=60.0)
            run_simulate(folder / f"run{i:02d}.csv", opts)
        times = {}
        for jobs in (1, 2):
            walls = []
            for r in range(args.repeat):
                start = time.perf_counter()
                result = run_batch(folder, out_dir=Path(tmp) / f"out{jobs}_{r}", jobs=jobs)
                walls.append(time.perf_counter() - start)
                assert result.passed
            times[jobs] = statistics.median(walls)
            print(
                f"--jobs {jobs}: median {times[jobs]:.1f} s for {args.runs} one-minute runs"
                f" ({', '.join(f'{w:.1f}' for w in walls)})"
            )
        print(f"throughput --jobs 2 / --jobs 1: {times[1] / times[2]:.2f}x")


if __name__ == "__main__":
    main()
