"""Benchmark of issue 13: `slipcli tune-fdr` end to end on a 10-minute 1 kHz log (the
stop-and-go run repeated, `hour_csv(path, 600)`), in fresh processes: constant model,
linear model, and constant with --torque-scale (the log's torque columns 1.25x the truth).

Run: python bench/bench_tune.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hour_log import hour_columns

from slipcli.report.files import write_table

CASES = {
    "constant": [],
    "linear": ["--model", "linear"],
    "constant --torque-scale (torque 1.25x)": ["--torque-scale"],
}


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cols = hour_columns(600.0)
        plain = Path(tmp) / "ten_minutes.csv"
        write_table(cols, plain)
        scaled = dict(cols, torque_l=cols["torque_l"] * 1.25, torque_r=cols["torque_r"] * 1.25)
        gained = Path(tmp) / "ten_minutes_torque_1.25.csv"
        write_table(scaled, gained)
        for name, extra in CASES.items():
            log = gained if "--torque-scale" in extra else plain
            walls, cpus = [], []
            for r in range(args.repeat):
                out = Path(tmp) / f"out_{len(extra)}_{r}"
                command = [sys.executable, "-m", "slipcli", "tune-fdr", str(log), "--out"]
                command += [str(out), "--json", *extra]
                start, used = time.perf_counter(), _children_cpu_s()
                done = subprocess.run(command, check=True, capture_output=True, text=True)
                walls.append(time.perf_counter() - start)
                cpus.append(_children_cpu_s() - used)
            report = json.loads(done.stdout)
            fit = ", ".join(f"{k} {v['value']:.4g}" for k, v in report["fit"].items())
            print(
                f"{name}: median {statistics.median(walls):.1f} s"
                f" ({', '.join(f'{w:.1f}' for w in walls)}), CPU median"
                f" {statistics.median(cpus):.1f} s; {fit};"
                f" {report['evaluations']} integrations;"
                f" rmse {report['rmse_start_m']:.3g} -> {report['rmse_fit_m']:.3g} m"
            )


if __name__ == "__main__":
    main()
