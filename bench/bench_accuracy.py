"""Accuracy of every method and baseline on a varied set of simulated runs (issue 12).

Terrains, F_dr levels and drift, VO every 0.5-5 s with 2-20 mm noise, dropouts, jittered
stamps, a 250 Hz log, stop-and-go and reversing; the robot's F_dr_hat is 20 % off the true
mean (low on most runs, high on some). The seeds (500+) are not used by any test or by the
tuning of a default, so these runs are unseen by the methods.

Run: python bench/bench_accuracy.py [--set bench|own] [--runs N] [--json FILE]
(`--set own`: 14 other runs, seeds 900-913, for tuning and checking changes; the default
set stays unseen.)
Prints one table of position RMSE vs truth [mm] per run and method/baseline, the medians,
and the checks of issue 12's "done when" (each marked pass/FAIL).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from slipcli.estimation.run import Method, estimate
from slipcli.evaluation.metrics import baseline_tracks, compute_metrics
from slipcli.logs.align import align
from slipcli.logs.convert import log_from_columns
from slipcli.pipeline import SimulateOptions, simulate_columns
from slipcli.robot import Robot, with_overrides


@dataclass(frozen=True)
class Run:
    name: str
    opts: SimulateOptions
    fdr_factor: float = 0.8  # robot F_dr_hat / true mean
    jitter_s: float = 0.0  # uniform stamp jitter (every row)
    every: int = 1  # keep every n-th row (lower log rate); VO rows are kept


def _o(**kw) -> SimulateOptions:
    return SimulateOptions(**kw)


RUNS = (
    Run("paper-alu-1Hz-3mm", _o(scenario="paper", seed=500, vo_rate_hz=1, vo_noise_m=0.003)),
    Run(
        "paper-con-2Hz-10mm",
        _o(
            scenario="paper",
            seed=501,
            terrain="concrete",
            fdr_n=14,
            fdr_amplitude_n=1,
            vo_rate_hz=2,
            vo_noise_m=0.01,
        ),
    ),
    Run(
        "sg-alu-0.5Hz-drop",
        _o(
            scenario="stop_and_go",
            seed=502,
            fdr_n=18,
            fdr_amplitude_n=2,
            vo_rate_hz=0.5,
            vo_noise_m=0.005,
            vo_dropout=0.2,
        ),
    ),
    Run(
        "sg-con-1Hz-20mm",
        _o(
            scenario="stop_and_go",
            seed=503,
            terrain="concrete",
            fdr_n=12,
            fdr_amplitude_n=3,
            vo_rate_hz=1,
            vo_noise_m=0.02,
        ),
    ),
    Run(
        "long-alu-5s-2mm",
        _o(
            scenario="long",
            seed=504,
            duration_s=90,
            fdr_amplitude_n=3,
            vo_rate_hz=0.2,
            vo_noise_m=0.002,
        ),
    ),
    Run(
        "long-con-5s-10mm",
        _o(
            scenario="long",
            seed=505,
            duration_s=90,
            terrain="concrete",
            fdr_n=20,
            fdr_amplitude_n=1,
            vo_rate_hz=0.2,
            vo_noise_m=0.01,
        ),
    ),
    Run(
        "long-alu-2Hz-20mm-drop",
        _o(
            scenario="long",
            seed=506,
            duration_s=60,
            fdr_n=13,
            fdr_amplitude_n=2,
            vo_rate_hz=2,
            vo_noise_m=0.02,
            vo_dropout=0.3,
        ),
    ),
    Run(
        "long-con-speedF",
        _o(
            scenario="long",
            seed=507,
            duration_s=60,
            terrain="concrete",
            fdr_n=15,
            fdr_speed_coeff_ns_per_m=5,
            vo_rate_hz=1,
            vo_noise_m=0.005,
        ),
    ),
    Run(
        "sg-alu-5s-3mm",
        _o(scenario="stop_and_go", seed=508, vo_rate_hz=0.2, vo_noise_m=0.003),
    ),
    Run(
        "paper-alu-0.5Hz-jitter",
        _o(
            scenario="paper",
            seed=509,
            fdr_n=20,
            fdr_amplitude_n=3,
            vo_rate_hz=0.5,
            vo_noise_m=0.002,
        ),
        jitter_s=2e-4,
    ),
    Run(
        "long-alu-3s-8mm-jitter",
        _o(
            scenario="long",
            seed=510,
            duration_s=120,
            fdr_n=17,
            fdr_amplitude_n=3,
            vo_rate_hz=0.33,
            vo_noise_m=0.008,
            vo_dropout=0.1,
        ),
        jitter_s=2e-4,
    ),
    Run(
        "long-alu-250Hz",
        _o(scenario="long", seed=511, duration_s=60, vo_rate_hz=1, vo_noise_m=0.005),
        every=4,
    ),
    Run(
        "sg-alu-1Hz-high",
        _o(
            scenario="stop_and_go",
            seed=512,
            fdr_n=14,
            fdr_amplitude_n=1,
            vo_rate_hz=1,
            vo_noise_m=0.004,
        ),
        fdr_factor=1.2,
    ),
    Run(
        "long-con-2Hz-high",
        _o(
            scenario="long",
            seed=513,
            duration_s=60,
            terrain="concrete",
            fdr_amplitude_n=2,
            vo_rate_hz=2,
            vo_noise_m=0.003,
        ),
        fdr_factor=1.2,
    ),
)
# A second set (seeds 900+) for tuning and checking changes to kalman / smoothed, so that
# the 14 runs above stay unseen: other seeds, other mixes of terrain, rate, noise and drift.
OWN_RUNS = (
    Run(
        "own-paper-con-1Hz-5mm",
        _o(
            scenario="paper",
            seed=900,
            terrain="concrete",
            fdr_n=15,
            fdr_amplitude_n=2,
            vo_rate_hz=1,
            vo_noise_m=0.005,
        ),
    ),
    Run(
        "own-paper-alu-2Hz-15mm",
        _o(scenario="paper", seed=901, fdr_n=17, fdr_amplitude_n=1, vo_rate_hz=2, vo_noise_m=0.015),
    ),
    Run(
        "own-sg-con-0.5Hz-3mm",
        _o(
            scenario="stop_and_go",
            seed=902,
            terrain="concrete",
            fdr_n=16,
            fdr_amplitude_n=2,
            vo_rate_hz=0.5,
            vo_noise_m=0.003,
        ),
    ),
    Run(
        "own-sg-alu-2Hz-10mm-drop",
        _o(
            scenario="stop_and_go",
            seed=903,
            fdr_n=15,
            fdr_amplitude_n=3,
            vo_rate_hz=2,
            vo_noise_m=0.01,
            vo_dropout=0.3,
        ),
    ),
    Run(
        "own-long-alu-5s-5mm",
        _o(
            scenario="long",
            seed=904,
            duration_s=80,
            fdr_n=15,
            fdr_amplitude_n=2,
            vo_rate_hz=0.2,
            vo_noise_m=0.005,
        ),
    ),
    Run(
        "own-long-con-5s-3mm",
        _o(
            scenario="long",
            seed=905,
            duration_s=80,
            terrain="concrete",
            fdr_n=18,
            fdr_amplitude_n=3,
            vo_rate_hz=0.2,
            vo_noise_m=0.003,
        ),
    ),
    Run(
        "own-sg-alu-5s-10mm",
        _o(
            scenario="stop_and_go",
            seed=906,
            fdr_n=17,
            fdr_amplitude_n=1,
            vo_rate_hz=0.2,
            vo_noise_m=0.01,
        ),
    ),
    Run(
        "own-long-alu-1Hz-20mm",
        _o(
            scenario="long",
            seed=907,
            duration_s=60,
            fdr_n=14,
            fdr_amplitude_n=1,
            vo_rate_hz=1,
            vo_noise_m=0.02,
        ),
    ),
    Run(
        "own-long-con-2Hz-10mm",
        _o(
            scenario="long",
            seed=908,
            duration_s=60,
            terrain="concrete",
            fdr_n=16,
            fdr_amplitude_n=1,
            vo_rate_hz=2,
            vo_noise_m=0.01,
        ),
    ),
    Run(
        "own-long-alu-speedF-3s",
        _o(
            scenario="long",
            seed=909,
            duration_s=90,
            fdr_n=12,
            fdr_speed_coeff_ns_per_m=8,
            vo_rate_hz=0.33,
            vo_noise_m=0.004,
        ),
    ),
    Run(
        "own-paper-con-0.5Hz-2mm-high",
        _o(
            scenario="paper",
            seed=910,
            terrain="concrete",
            fdr_n=16,
            fdr_amplitude_n=1,
            vo_rate_hz=0.5,
            vo_noise_m=0.002,
        ),
        fdr_factor=1.2,
    ),
    Run(
        "own-long-alu-250Hz-2Hz",
        _o(
            scenario="long",
            seed=911,
            duration_s=60,
            fdr_n=16,
            fdr_amplitude_n=2,
            vo_rate_hz=2,
            vo_noise_m=0.005,
        ),
        every=4,
    ),
    Run(
        "own-sg-con-1Hz-8mm-jitter",
        _o(
            scenario="stop_and_go",
            seed=912,
            terrain="concrete",
            fdr_n=14,
            fdr_amplitude_n=1,
            vo_rate_hz=1,
            vo_noise_m=0.008,
        ),
        jitter_s=2e-4,
    ),
    Run(
        "own-long-alu-5s-2mm-high",
        _o(
            scenario="long",
            seed=913,
            duration_s=90,
            fdr_n=18,
            fdr_amplitude_n=3,
            vo_rate_hz=0.2,
            vo_noise_m=0.002,
        ),
        fdr_factor=1.2,
    ),
)
OWN_RUNS += (
    Run(
        "own-paper-con-2Hz-20mm",
        _o(
            scenario="paper",
            seed=914,
            terrain="concrete",
            fdr_n=13,
            fdr_amplitude_n=1,
            vo_rate_hz=2,
            vo_noise_m=0.02,
        ),
    ),
    Run(
        "own-sg-con-2Hz-15mm",
        _o(
            scenario="stop_and_go",
            seed=915,
            terrain="concrete",
            fdr_n=15,
            fdr_amplitude_n=2,
            vo_rate_hz=2,
            vo_noise_m=0.015,
        ),
    ),
)  # concrete with noisy VO: where the wheels alone are hard to beat
SETS = {"bench": RUNS, "own": OWN_RUNS}
CAUSAL = ("wheel_odometry", "vo_reset", "wheel_kf")
OFFLINE = ("wheel_rts",)


def columns_for(run: Run) -> dict[str, np.ndarray]:
    cols = simulate_columns(run.opts)
    n = cols["t"].size
    if run.every > 1:
        keep = (np.arange(n) % run.every == 0) | np.isfinite(cols["vo_x"])
        cols = {k: v[keep] for k, v in cols.items()}
    if run.jitter_s:
        rng = np.random.default_rng(run.opts.seed)
        cols["t"] = cols["t"] + rng.uniform(-run.jitter_s, run.jitter_s, cols["t"].size)
    return cols


def evaluate(run: Run) -> dict[str, float]:
    """Position RMSE vs truth [m] of every method and baseline on one run."""
    robot = with_overrides(Robot(), driving_resistance_n=run.opts.fdr_n * run.fdr_factor)
    aligned = align(log_from_columns(run.name, robot, columns_for(run)), robot)
    out: dict[str, float] = {}
    baselines = None
    for method in Method:
        est = estimate(aligned, robot, method)
        if baselines is None:  # the same for every method: wheels and VO only
            baselines = baseline_tracks(est, aligned, robot)
        stats = compute_metrics(est, aligned, baselines)["position"]["tracks"]
        out[method.value] = stats["estimate"]["rmse_m"]
        for name, values in stats.items():
            if name != "estimate":
                out.setdefault(name, values["rmse_m"])
    return out


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def checks(
    rows: dict[str, dict[str, float]], runs: tuple[Run, ...] = RUNS
) -> list[tuple[str, bool, str]]:
    """Issue 12's "done when", on these runs."""
    names = list(rows)
    med = {k: _median([rows[r][k] for r in names if k in rows[r]]) for k in rows[names[0]]}
    causal = [b for b in CAUSAL if b in med]
    best_causal = min(causal, key=med.get)
    out = []
    if "vo_reset" in med:
        out.append(
            (
                "B median <= vo_reset median",
                med["B"] <= med["vo_reset"],
                f"{med['B'] * 1e3:.2f} vs {med['vo_reset'] * 1e3:.2f} mm",
            )
        )
    for method, pool in (
        ("kalman", causal),
        ("smoothed", causal + [b for b in OFFLINE if b in med]),
    ):
        if method not in med:
            continue
        ratio = med[method] / med[best_causal]
        out.append(
            (
                f"{method} median <= 0.6x best causal baseline median ({best_causal})",
                ratio <= 0.6,
                f"{ratio:.2f}x",
            )
        )
        worst = max(rows[r][method] / (1.2 * min(rows[r][b] for b in pool) + 1e-3) for r in names)
        out.append(
            (
                f"{method}: no run worse than 1.2x (+1 mm) its best baseline",
                worst <= 1.0,
                f"worst run at {worst:.2f} of the bound",
            )
        )
    if "smoothed" in med and "wheel_rts" in med:
        ratio = med["smoothed"] / med["wheel_rts"]
        out.append(("smoothed median <= 0.95x wheel_rts", ratio <= 0.95, f"{ratio:.2f}x"))
        sparse = [r for r, run in zip(names, runs, strict=False) if run.opts.vo_rate_hz <= 0.2]
        if sparse:
            ratio = _median([rows[r]["smoothed"] for r in sparse]) / _median(
                [rows[r]["wheel_rts"] for r in sparse]
            )
            out.append(
                ("smoothed <= 0.7x wheel_rts with VO every 5 s", ratio <= 0.7, f"{ratio:.2f}x")
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=None, help="first N runs only")
    parser.add_argument("--json", default=None, help="also write the table as JSON")
    parser.add_argument(
        "--set", choices=tuple(SETS), default="bench",
        help="bench: the 14 unseen runs (seeds 500+); own: the tuning/check runs (seeds 900+)",
    )  # fmt: skip
    args = parser.parse_args()
    runs = SETS[args.set]
    rows: dict[str, dict[str, float]] = {}
    started = time.perf_counter()
    for run in runs[: args.runs]:
        rows[run.name] = evaluate(run)
        print(f"  {run.name}: done ({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    cols = list(next(iter(rows.values())))
    print("| run | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for name, row in rows.items():
        best = min(row[c] for c in cols if c in CAUSAL + OFFLINE)
        cells = [f"{row[c] * 1e3:.1f}" + ("*" if row[c] <= best else "") for c in cols]
        print(f"| {name} | " + " | ".join(cells) + " |")
    medians = [_median([row[c] for row in rows.values()]) * 1e3 for c in cols]
    print("| **median** | " + " | ".join(f"**{m:.1f}**" for m in medians) + " |")
    print("\nposition RMSE vs truth [mm]; * marks methods at or below the run's best baseline")
    for text, ok, figure in checks(rows, runs[: args.runs]):
        print(f"- {'pass' if ok else 'FAIL'}: {text}: {figure}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(rows, f, indent=2)


if __name__ == "__main__":
    main()
