"""kalman and smoothed on many VO draws of one simulated plant (issue 12, firm ground).

The simulator's plant is deterministic: a run's seed draws only VO's noise and dropouts. So
one bench run is one VO draw, and a change's effect on that kind of run is measured on many
draws of the same plant, paired (the same draws before and after). Default plant: the
bench's paper-con-2Hz-10mm (paper scenario, concrete, F_dr 14 N +- 1 N, VO 2 Hz 10 mm,
F_dr_hat 0.8x); seeds 1000 on, which no bench set or test uses.

Run: python bench/bench_draws.py [--run NAME] [--draws N] [--json FILE]
(`--run`: any run name of bench_accuracy.py's sets.) Prints the medians and means of
kalman, smoothed and the wheel-speed baselines, on how many draws smoothed beats kalman,
and how many draws pass issue 12's per-run bound (1.2x + 1 mm of the best baseline).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics

import numpy as np
from bench_accuracy import OWN_RUNS, RUNS, evaluate

POOLS = {"kalman": ("wheel_odometry", "vo_reset", "wheel_kf"),
         "smoothed": ("wheel_odometry", "vo_reset", "wheel_kf", "wheel_rts")}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--run", default="paper-con-2Hz-10mm", help="a bench_accuracy run name")
    parser.add_argument("--draws", type=int, default=12, help="VO draws (seeds 1000 on)")
    parser.add_argument("--json", default=None, help="also write every draw's RMSE [m]")
    args = parser.parse_args()
    runs = {run.name: run for run in RUNS + OWN_RUNS}
    if args.run not in runs:
        parser.error(f"unknown run {args.run!r}; one of: {', '.join(runs)}")
    base = runs[args.run]
    rows = []
    for seed in range(1000, 1000 + args.draws):
        run = dataclasses.replace(base, opts=dataclasses.replace(base.opts, seed=seed))
        rows.append(evaluate(run))
    for name in ("wheel_odometry", "wheel_kf", "wheel_rts", "kalman", "smoothed"):
        x = np.array([row[name] for row in rows]) * 1e3
        print(f"{name:15s} median {statistics.median(x):6.2f} mm  mean {x.mean():6.2f} mm")
    wins = sum(row["smoothed"] < row["kalman"] for row in rows)
    print(f"smoothed below kalman on {wins} of {len(rows)} draws")
    for method, pool in POOLS.items():
        ok = sum(row[method] <= 1.2 * min(row[b] for b in pool) + 1e-3 for row in rows)
        print(f"{method}: within the per-run bound on {ok} of {len(rows)} draws")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
