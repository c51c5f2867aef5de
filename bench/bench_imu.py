"""What the IMU's forward acceleration gives kalman and smoothed (issue 14), on simulated runs.

The `paper` (14 s) and `stop_and_go` (34 s) scenarios on alumina and concrete, VO every 1, 2
and 5 s, seeds 0-5, with a 100 Hz accelerometer (0.05 m/s^2 noise, 0.2 m/s^2 bias): each run
estimated with and without the IMU (the same log, its IMU dropped).

Run: python bench/bench_imu.py
Prints one table row per case: position RMSE vs truth [mm], median of the 6 runs without ->
with the IMU, how many runs got better and the worst run's ratio.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_kalman_imu import _with_and_without  # noqa: E402

from slipcli.estimation.methods import Method  # noqa: E402


def main() -> None:
    print("| run | kalman [mm] | smoothed [mm] |\n|---|---|---|")
    for vo_period_s in (1.0, 2.0, 5.0):
        for scenario in ("paper", "stop_and_go"):
            for terrain in ("alumina", "concrete"):
                cells = []
                for method in (Method.KALMAN, Method.SMOOTHED):
                    pairs = [
                        _with_and_without(
                            method, scenario=scenario, seed=seed,
                            vo_rate_hz=1.0 / vo_period_s, terrain=terrain,
                        )[:2]
                        for seed in range(6)
                    ]  # fmt: skip
                    before = statistics.median(a for a, _ in pairs)
                    after = statistics.median(b for _, b in pairs)
                    better = sum(b < a for a, b in pairs)
                    worst = max(b / a for a, b in pairs)
                    cells.append(f"{before:.1f} -> {after:.1f} ({better}/6, worst {worst:.1f}x)")
                row = f"{scenario}, {terrain}, VO {vo_period_s:g} s"
                print(f"| {row} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
