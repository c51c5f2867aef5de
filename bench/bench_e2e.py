"""Benchmark of issue 17's speed targets, as same-run ratios (the machine is shared):

- `slipcli estimate` on the one-hour 1 kHz CSV end to end, against a fresh
  `python -c "import pandas; pandas.read_csv(FILE)"` on the same file, run alternately;
- `slipcli estimate sample_logs/paper.csv` (numba's cache warm), `slipcli --help`,
  `slipcli info` on the sample logs.

Every command runs in a fresh process; wall time and the children's CPU time (user + system)
are printed as medians. Run: python bench/bench_e2e.py [--repeat 3] [--csv PATH]
[--format parquet] (--csv keeps the 449 MB log between runs; it is written there once;
--format: the hour's trajectory as Parquet). With a CSV trajectory it also prints the floor
that file sets: pyarrow's CSV writer alone on the same table, against pandas' read.

`--stages` prints where one end-to-end run of the one-hour CSV spends its time instead: each
step of `run_estimate` timed in a fresh process (CPU of all threads while the step ran, of
it the kernel's, which is mostly page faults of fresh memory here; minor page faults, the
peak RSS after the step, and wall; indented rows are inside the row above them, a step
called several times is summed). trajectory.csv is written on a thread beside the steps from
the baselines to the plots, so those rows' CPU includes the writer's share meanwhile and its
own row is its thread's wall time.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hour_log import hour_csv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SLIPCLI = [sys.executable, "-m", "slipcli"]


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(command: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of one fresh process."""
    cpu, start = _cpu(), time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - start, _cpu() - cpu


def _line(name: str, runs: list[tuple[float, float]]) -> str:
    wall = statistics.median(r[0] for r in runs)
    cpu = statistics.median(r[1] for r in runs)
    return f"{name}: median {wall:.2f} s wall, {cpu:.2f} s CPU ({len(runs)} runs)"


def short_commands(repeat: int, out: Path) -> None:
    run([*SLIPCLI, "estimate", "sample_logs/paper.csv", "--out", str(out / "warm")])  # cache
    runs = [
        run([*SLIPCLI, "estimate", "sample_logs/paper.csv", "--out", str(out / f"p{i}")])
        for i in range(repeat)
    ]
    print(_line("slipcli estimate sample_logs/paper.csv", runs))
    print(_line("slipcli --help", [run([*SLIPCLI, "--help"]) for _ in range(repeat)]))
    for log in ("paper.csv", "long.parquet", "stop_and_go.csv.gz"):
        runs = [run([*SLIPCLI, "info", f"sample_logs/{log}"]) for _ in range(repeat)]
        print(_line(f"slipcli info sample_logs/{log}", runs))
    floor = [sys.executable, "-c", "import numpy, pyarrow, click, yaml"]  # what info needs
    print(_line("floor of info: python -c 'import numpy, pyarrow, click, yaml'",
                [run(floor) for _ in range(repeat)]))  # fmt: skip


def hour_ratio(csv: Path, repeat: int, out: Path, trajectory_format: str = "csv") -> None:
    pandas = [sys.executable, "-c", f"import pandas; pandas.read_csv({str(csv)!r})"]
    reads, ends = [], []
    for i in range(repeat):  # alternately, so both see the same load
        reads.append(run(pandas))
        command = [*SLIPCLI, "estimate", str(csv), "--out", str(out / f"h{i}")]
        if trajectory_format != "csv":  # an older tree may not know --format
            command += ["--format", trajectory_format]
        ends.append(run(command))
    print(_line("pandas.read_csv of the one-hour CSV (fresh process)", reads))
    print(
        _line(
            f"slipcli estimate on the same CSV, end to end (trajectory.{trajectory_format})", ends
        )
    )
    ratio = statistics.median(e[0] for e in ends) / statistics.median(r[0] for r in reads)
    per_round = statistics.median(e[0] / r[0] for e, r in zip(ends, reads, strict=True))
    cpu = statistics.median(e[1] for e in ends) / statistics.median(r[1] for r in reads)
    print(
        f"ratio end to end / pandas.read_csv: {ratio:.2f}x wall (median of per-round ratios"
        f" {per_round:.2f}x), {cpu:.2f}x CPU; target < 3x"
    )
    # The floor a CSV trajectory sets: pyarrow's writer alone on the same table (read back
    # from the run's trajectory.csv; only the write is timed, inside the process)
    trajectory = out / "h0" / "trajectory.csv"
    if trajectory.exists():
        code = (
            "import time, pyarrow.csv as c\n"
            f"t = c.read_csv({str(trajectory)!r})\n"
            "s = time.process_time()\n"
            f"c.write_csv(t, {str(out / 'again.csv')!r})\n"
            "print(time.process_time() - s)\n"
        )
        writes = [
            float(
                subprocess.run(
                    [sys.executable, "-c", code], capture_output=True, text=True, check=True
                ).stdout
            )  # fmt: skip
            for _ in range(repeat)
        ]
        write = statistics.median(writes)
        read = statistics.median(r[1] for r in reads)
        print(
            f"pyarrow's CSV writer alone on that trajectory.csv"
            f" ({trajectory.stat().st_size / 1e6:.0f} MB): median {write:.2f} s CPU ="
            f" {write / read:.2f}x pandas.read_csv's CPU"
        )


STAGES = """
import resource, sys, time
def usage():  # user s, system s, minor page faults, peak RSS MB
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime, r.ru_minflt, r.ru_maxrss / 1024
start_wall = time.perf_counter()
import slipcli.cli, slipcli.pipeline.estimate as pe
try:  # what `slipcli estimate` sets before it reads (an older tree has no slipcli.memory)
    from slipcli.memory import keep_freed_memory
    keep_freed_memory()
except ImportError:
    pass
rows = {"start-up and imports (numba, matplotlib, pyarrow, slipcli)":
        [*usage()[:3], time.perf_counter() - start_wall, 1, usage()[3]]}
def timed(module, name, label):
    inner = getattr(module, name, None)
    if inner is None:  # an older tree (before/after comparisons)
        return
    def wrapper(*args, **kwargs):
        before, wall = usage(), time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            after = usage()
            row = rows.setdefault(label, [0.0, 0.0, 0, 0.0, 0, 0.0])
            for i in range(3):
                row[i] += after[i] - before[i]
            row[3] += time.perf_counter() - wall
            row[4] += 1
            row[5] = after[3]
    setattr(module, name, wrapper)
for name, label in [("open_log", "read CSV (pyarrow, SHA-256, column copies, convert)"),
        ("align", "align"), ("estimate", "estimate (method default: B)"),
        ("truth_on_grid", "truth on the grid"),
        ("baseline_tracks", "baselines (vo_reset, wheel_kf, wheel_rts)"),
        ("compute_metrics", "metrics"), ("check_health", "health"),
        ("_write_trajectory", "trajectory.csv: columns rounded, then pyarrow's CSV writer"),
        ("trajectory_columns", "  trajectory columns, rounded"),
        ("write_table", "  trajectory.csv (pyarrow), whole"),
        ("write_csv_parts", "  trajectory.csv (pyarrow), in parts (with the rounding)"),
        ("to_json", "report.json"), ("report_markdown", "report.md"), ("_plots", "plots"),
        ("overview_figure", "  overview.png")]:
    timed(pe, name, label)
timed(pe.tracks, "along_tracks", "tracks for TUM")
before, wall = usage(), time.perf_counter()
pe.run_estimate(sys.argv[1], out_dir=sys.argv[2])
after = usage()
rows["whole run_estimate"] = [*(a - b for a, b in zip(after[:3], before[:3])),
                              time.perf_counter() - wall, 1, after[3]]
rows["process total"] = [*after[:3], time.perf_counter() - start_wall, 1, after[3]]
for label, (user, system, faults, wall, calls, peak) in rows.items():
    calls = f" ({calls} calls)" if calls > 1 else ""
    print(f"| {label}{calls} | {user + system:.2f} | {system:.2f} | {faults / 1e3:.0f} k |"
          f" {peak:.0f} | {wall:.2f} |")
"""


def stages(csv: Path, out: Path) -> None:
    """The stage table of one end-to-end run (fresh process, numba's cache warm)."""
    run([*SLIPCLI, "estimate", "sample_logs/paper.csv", "--out", str(out / "warm")])  # cache
    print(
        "| step | CPU s (user + sys, all threads) | of it sys | page faults | peak RSS MB |"
        " wall s |\n|---|---|---|---|---|---|",
        flush=True,
    )
    subprocess.run([sys.executable, "-c", STAGES, str(csv), str(out / "stages")], check=True,
                   cwd=ROOT)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--csv", type=Path, default=None)
    parser.add_argument("--skip-hour", action="store_true")
    parser.add_argument("--stages", action="store_true")
    parser.add_argument("--format", choices=("csv", "parquet"), default="csv",
                        help="the hour's trajectory format (csv: the default output)")  # fmt: skip
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        if args.stages:
            stages(hour_csv(args.csv or out / "hour.csv"), out)
            return
        short_commands(max(args.repeat, 3), out)
        if args.skip_hour:
            return
        csv = hour_csv(args.csv or out / "hour.csv")
        print(f"one-hour CSV: {csv.stat().st_size / 1e6:.0f} MB")
        hour_ratio(csv, args.repeat, out, args.format)


if __name__ == "__main__":
    main()
