"""Benchmark of issue 13: `slipcli tune-fdr` end to end on a 10-minute 1 kHz log (the
stop-and-go run repeated, `hour_csv(path, 600)`), in fresh processes: constant model,
linear model, and constant with --torque-scale (the log's torque columns 1.25x the truth).

Run: python bench/bench_tune.py [--repeat 3]

`--coverage N`: instead, how often the 95 % intervals cover the truth on N simulated 40 s
`long` runs (seeds 800 .. 800 + N - 1, used by no test but the seed-818 basin test): F_dr
alone (F_dr 8-24 N), and F_dr jointly with the torque gain (the torque column 0.6-1.5x);
and on how many of them the joint fit's position error is below the truth's (the fit found
the optimum, the optimum is not the truth). `--fdr-amplitude A`: F_dr drifts +-A N (the
simulator's default 0.5; 0: constant). It ends with the decomposition of the joint misses
per parameter: the errors' median and spread across seeds against the median reported
standard error (half-width / t quantile), and the error a Gauss-Newton step from the truth
predicts (-H^-1 J^T r at the true parameters) against the fit's: a miss with a small
predicted step is the error surface's shape (the valley), not noise the interval missed.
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


def coverage(n: int, amplitude_n: float) -> None:
    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from conftest import aligned_from, simulated
    from scipy.special import stdtrit

    from slipcli.errors import SlipError
    from slipcli.evaluation import tune, tune_interval
    from slipcli.robot import Robot

    hits = {"fdr_n alone": [], "fdr_n joint": [], "torque_scale joint": []}
    below_truth = []
    rel = {tune.FDR: [], tune.SCALE: []}  # joint fit's error / truth
    rel_se = {tune.FDR: [], tune.SCALE: []}  # reported standard error / truth
    rel_step = {tune.FDR: [], tune.SCALE: []}  # Gauss-Newton step from the truth / truth
    for seed in range(800, 800 + n):
        rng = np.random.default_rng(seed)
        fdr = float(rng.uniform(8, 24))
        gain = float(np.exp(rng.uniform(np.log(0.6), np.log(1.5))))
        cols = simulated(
            scenario="long", seed=seed, duration_s=40.0, fdr_n=fdr, fdr_amplitude_n=amplitude_n
        )
        moving = np.abs(cols["gt_v"]) > 0.01
        truth = float(np.mean(cols["gt_fdr"][moving]))
        alone = tune.fit([tune.prepare("sim", aligned_from(cols), Robot(), "truth")],
                         (tune.FDR,), np.array([16.0]))  # fmt: skip
        hits["fdr_n alone"].append(alone.low[0] <= truth <= alone.high[0])
        for key in ("torque_l", "torque_r"):
            cols[key] = cols[key] * gain
        run = tune.prepare("sim", aligned_from(cols), Robot(), "truth")
        try:
            f = tune.fit([run], (tune.FDR, tune.SCALE), np.array([16.0, 1.0]))
        except SlipError as e:
            print(f"seed {seed}: joint fit refused: {e}")
            continue
        truths = (truth, 1.0 / gain)
        ok = [f.low[i] <= truths[i] <= f.high[i] for i in range(2)]
        rms = [
            float(np.sqrt(np.mean(run.residual({tune.FDR: a, tune.SCALE: b}) ** 2)))
            for a, b in (truths, f.params)
        ]
        below_truth.append(rms[1] < rms[0])
        names, p0 = (tune.FDR, tune.SCALE), np.array(truths)
        jac = tune_interval.jacobian(run, names, p0, tune_interval.steps_for(names, p0))
        r0 = run.residual(dict(zip(names, p0, strict=True)))
        step = -np.linalg.solve(jac.T @ jac, jac.T @ r0)
        for i, n in enumerate(names):
            rel[n].append((f.params[i] - p0[i]) / p0[i])
            rel_se[n].append((f.high[i] - f.low[i]) / 2 / stdtrit(f.dof, 0.975) / p0[i])
            rel_step[n].append(step[i] / p0[i])
        hits["fdr_n joint"].append(ok[0])
        hits["torque_scale joint"].append(ok[1])
        print(
            f"seed {seed}: F_dr {truth:.3f} alone {alone.params[0]:.3f}"
            f" [{alone.low[0]:.3f}, {alone.high[0]:.3f}]; joint {f.params[0]:.3f}"
            f" [{f.low[0]:.3f}, {f.high[0]:.3f}], gain {truths[1]:.4f} fit {f.params[1]:.4f}"
            f" [{f.low[1]:.4f}, {f.high[1]:.4f}]; rms at truth {rms[0] * 1e3:.1f} mm,"
            f" at fit {rms[1] * 1e3:.1f} mm",
            flush=True,
        )
    for name, h in hits.items():
        print(f"{name}: {sum(h)} of {len(h)} intervals cover the truth")
    print(f"joint fit's error below the truth's on {sum(below_truth)} of {len(below_truth)}")
    print("joint fit, per parameter (% of the truth; runs with |error| < 50 %):")
    for n in rel:
        e, se, st = (np.array(v) * 100 for v in (rel[n], rel_se[n], rel_step[n]))
        ok = np.abs(e) < 50
        print(
            f"  {n}: error median {np.median(e):+.2f}, mean {np.mean(e[ok]):+.2f}, spread"
            f" across seeds (sd) {np.std(e[ok]):.2f}; median reported se {np.median(se):.2f}"
            f" ({np.std(e[ok]) / np.median(se):.1f}x smaller than the spread); median"
            f" |error| / |step from the truth| {np.median(np.abs(e) / np.abs(st)):.1f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--coverage", type=int, default=0, metavar="N")
    parser.add_argument("--fdr-amplitude", type=float, default=0.5, metavar="A")
    args = parser.parse_args()
    if args.coverage:
        coverage(args.coverage, args.fdr_amplitude)
        return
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
