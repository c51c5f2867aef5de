"""Benchmark of issue 3: estimator core throughput (A, B, kalman, smoothed and the VO
baselines), ratio to the literal reference, the compiled loops' load time in a fresh
process, and `slipcli estimate` end to end on a one-hour 1 kHz CSV (time, peak memory).

Run: python bench/bench_estimate.py [--repeat 5] [--skip-e2e] [--split]
(--split: only where B, kalman and smoothed spend estimate()'s CPU, callee by callee: thread
CPU of one estimate(aligned, robot, method) call from aligned arrays, warm (compiled loops
loaded, the log already aligned), user and system time apart; the system part is the
kernel's page faults on fresh memory, which on this VM cost from 7 to 60 us each and so
vary from run to run far more than the user part)
Prints medians; the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hour_log import hour_columns, hour_csv, time_estimate  # noqa: E402

from slipcli.estimation.baselines import vo_baselines  # noqa: E402
from slipcli.estimation.reference import integrate_reference  # noqa: E402
from slipcli.estimation.run import Method, build_problem, estimate, observe  # noqa: E402
from slipcli.estimation.sre import integrate_fast  # noqa: E402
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


LOAD = """
import time
start = time.perf_counter()
from slipcli.estimation.run import load_kernels
imported = time.perf_counter()
load_kernels()
print(imported - start, time.perf_counter() - imported)
"""


def _load_times(repeat: int) -> tuple[float, float]:
    """(import, load) seconds of the estimator in fresh processes, from numba's disk cache."""
    runs = []
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", LOAD], capture_output=True, check=True)
        runs.append(tuple(float(v) for v in out.stdout.split()))
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


PARTS = [  # (module, function, label): estimate()'s callees, for the kalman/smoothed split
    ("run", "observe", "observer (dfo kernel, both wheels)"),
    ("run", "heading_of", "heading layer (estimation.heading: level fit + filter)"),
    ("heading", "fit_levels", "  of it: the heading level fit"),
    ("run", "build_problem", "segmenting the force sum (build_problem)"),
    ("run", "wheel_odometry", "wheel odometry"),
    ("run", "vo_along_track", "VO along the track"),
    ("run", "fuse", "fuse: level fit + Kalman filter [+ RTS] + rebuild (the filter kernels)"),
    ("run", "slip_ratio", "slip ratios"),
    ("run", "planar_layer", "planar layer (x, y, yaw and y_std)"),
]


def split(aligned, robot, method: Method, repeat: int) -> None:
    """Where estimate(aligned, robot, method) spends its CPU: thread time per callee, the
    median run of `repeat`."""
    import collections

    import slipcli.estimation.heading as heading
    import slipcli.estimation.run as run

    modules = {"run": run, "heading": heading}
    spent: dict[str, float] = collections.defaultdict(float)
    saved = []
    for module, name, label in PARTS:
        inner = getattr(modules[module], name)
        saved.append((modules[module], name, inner))

        def wrapper(*args, _inner=inner, _label=label, **kwargs):
            cpu = time.thread_time()
            try:
                return _inner(*args, **kwargs)
            finally:
                spent[_label] += time.thread_time() - cpu

        setattr(modules[module], name, wrapper)
    try:
        runs = []
        for _ in range(repeat):
            spent.clear()
            cpu, use = time.thread_time(), resource.getrusage(resource.RUSAGE_THREAD)
            run.estimate(aligned, robot, method)
            end = resource.getrusage(resource.RUSAGE_THREAD)
            kernel, faults = end.ru_stime - use.ru_stime, end.ru_minflt - use.ru_minflt
            runs.append((time.thread_time() - cpu, dict(spent), kernel, faults))
    finally:
        for module, name, inner in saved:
            setattr(module, name, inner)
    total, parts, kernel, faults = sorted(runs, key=lambda r: r[0])[len(runs) // 2]
    n = aligned.n
    rate = n / total / 1e6
    print(
        f"{method.value}: estimate() {total:.3f} s CPU ({total - kernel:.3f} user + {kernel:.3f}"
        f" system: {faults} page faults), {rate:.1f} M samples/s; split:"
    )
    for _, _, label in PARTS:
        if label in parts:
            print(f"  {label}: {parts[label]:.3f} s ({100 * parts[label] / total:.0f} %)")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--skip-e2e", action="store_true")
    parser.add_argument("--split", action="store_true", help="only the kalman/smoothed split")
    args = parser.parse_args()
    if args.split:
        robot = Robot()
        aligned = align(log_from_columns("hour", robot, hour_columns()), robot)
        for method in (Method.B, Method.KALMAN, Method.SMOOTHED):
            estimate(aligned, robot, method)  # warm
            split(aligned, robot, method, args.repeat)
        return
    imported, loaded = _load_times(args.repeat)
    print(
        f"fresh process: import slipcli.estimation {imported:.2f} s,"
        f" compiled loops from the cache {loaded:.2f} s"
    )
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
    observer = _median_time(lambda: observe(aligned, robot), args.repeat)
    print(f"observer, both wheels: {n / observer / 1e6:.1f} M samples/s ({observer:.3f} s)")
    wheels = observe(aligned, robot)
    for method in (Method.A, Method.B):
        problem = build_problem(aligned, robot, method, wheels)
        integrator = _median_time(lambda p=problem: integrate_fast(p), args.repeat)
        core = _median_time(lambda m=method: estimate(aligned, robot, m), args.repeat)
        # The literal references run on the first 120 s of the same arrays (they are slow).
        problem_short = build_problem(short, robot, method, observe(short, robot, reference=True))
        fast_short = _median_time(lambda p=problem_short: integrate_fast(p), args.repeat)
        ref_short = _median_time(lambda p=problem_short: integrate_reference(p), 1)
        core_short = _median_time(lambda m=method: estimate(short, robot, m), args.repeat)
        core_ref_short = _median_time(lambda m=method: estimate(short, robot, m, reference=True), 1)
        label = "SRE+ISO" if method is Method.B else "SRE"
        print(
            f"Estimation {method.value}: {label} integrator {n / integrator / 1e6:.1f} M samples/s"
            f" ({integrator:.3f} s), {ref_short / fast_short:.0f}x its literal reference"
            f" ({short.n / ref_short / 1e3:.0f} k samples/s);"
            f" estimate() (observer + integrator + slip ratios + wheel odometry)"
            f" {n / core / 1e6:.1f} M samples/s ({core:.3f} s),"
            f" {core_ref_short / core_short:.0f}x the literal reference of both"
        )
    for method in (Method.KALMAN, Method.SMOOTHED):
        core = _median_time(lambda m=method: estimate(aligned, robot, m), args.repeat)
        tracemalloc.start()
        est = estimate(aligned, robot, method)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(
            f"{method.value}: estimate() (observer + level fit + filter"
            f"{' + smoother' if method is Method.SMOOTHED else ''} + rebuild)"
            f" {n / core / 1e6:.1f} M samples/s ({core:.3f} s), peak numpy memory"
            f" {peak / 1e6:.0f} MB"
        )
        print("  levels: " + ", ".join(f"{k} {v:.3g}" for k, v in est.noise.items()))
    vo = aligned.vo
    base = _median_time(
        lambda: vo_baselines(aligned.time_s, est.v_wo_mps, est.x_wo_m, vo.time_s,
                             vo.along_track_m(), None, robot.noise),
        args.repeat,
    )  # fmt: skip
    rate = n / base / 1e6
    print(f"baselines (vo_reset, wheel_kf, wheel_rts): {rate:.1f} M samples/s ({base:.3f} s)")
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
