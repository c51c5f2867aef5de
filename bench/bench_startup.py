"""Benchmark of issue 17's start-up targets: `slipcli estimate sample_logs/paper.csv` < 2 s
warm, `slipcli --help` and `slipcli info` < 0.3 s, beside the floors the libraries set.

Every command runs in a fresh process, the commands interleaved round by round so that each
sees the same load; printed: median and fastest wall time, median CPU time (user + system
of the child), over `--repeat` rounds (default 7), and the load average before and after
(on the 2-core machine shared with other jobs only CPU times and same-run comparisons carry
over; the targets are wall times on a quiet machine). The floors end through os._exit, as
slipcli's console script does (cli.main), so neither pays Python's teardown.

"Warm" means numba's disk cache of the compiled loops is filled (one untimed round of
every command first) and, with `--pyc`, Python's bytecode caches too: this machine sets
PYTHONDONTWRITEBYTECODE=1, so without `--pyc` every run compiles slipcli's own modules
from source, as a checkout's first run does (the bench prints which). `--pyc` keeps the
bytecode of every module in a temporary PYTHONPYCACHEPREFIX, not in the checkout.

`--tree DIR` (repeatable) times another checkout of slipcli side by side with this one
(e.g. `git archive BASE | tar -x -C /tmp/base`; its numba cache is filled by the untimed
run). The log is copied to a temporary folder first, so no output lands in the checkout.

`--stages` prints where one warm `estimate` of the log spends its CPU instead, step by step
in one fresh process (the libraries' imports, reading, the estimate with numba's set-up,
scoring, trajectory.csv, the plots; two steps repeated to show their own cost).

Run: python bench/bench_startup.py [--repeat 7] [--pyc] [--tree /tmp/base] [--stages]
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOORS = {
    "python -c pass": "pass",
    "import numpy, pyarrow, click, yaml (info's libraries)": "import numpy, pyarrow, click, yaml",
    "import numba": "import numba",
    "import matplotlib.figure + backend_agg": (
        "import matplotlib.figure, matplotlib.backends.backend_agg"
    ),
    "estimate's libraries, numba's target set up": (
        "import numpy, pyarrow, click, yaml, matplotlib.figure, matplotlib.backends.backend_agg\n"
        "import numba\n"
        "numba.njit(cache=False)(lambda x: x + 1)(1.0)"  # a first compile loads the target
    ),
}


# `--stages`: one warm `estimate` of the log in a fresh process, step by step (CPU of the
# process, user + system, at each mark; the steps of pipeline.run_estimate called one by
# one as it calls them, the report's Markdown and JSON left out).
STAGES = """
import resource, sys, time
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
rows = [("interpreter start (and the site .pth hooks)", cpu())]
def mark(name):
    rows.append((name, cpu()))
import numpy; mark("import numpy")
import pyarrow, pyarrow.csv, click, yaml; mark("import pyarrow, click, yaml")
import slipcli.cli; mark("import slipcli.cli (the click commands)")
import numba; mark("import numba")
import matplotlib.figure, matplotlib.backends.backend_agg; mark("import matplotlib.figure + Agg")
import slipcli.pipeline.estimate as pe; mark("import slipcli's pipeline, estimator, report")
from pathlib import Path
from slipcli.robot import load_robot
robot = load_robot(None)
aligned = pe.align(pe.open_log(Path(sys.argv[1]), robot), robot); mark("read and align")
est = pe.estimate(aligned, robot, None)
mark("estimate (B): numba's CPU target set up, the kernels loaded from the cache")
est = pe.estimate(aligned, robot, None); mark("  the same estimate again (its own CPU)")
truth = pe.truth_on_grid(est, aligned)
baselines = pe.baseline_tracks(est, aligned, robot)
report = pe.compute_metrics(est, aligned, baselines, None, truth)
health = pe.check_health(est, aligned, robot, truth)
pe.planar_metrics(est, aligned, robot); mark("truth, baselines, metrics, health")
out = Path(sys.argv[2]); out.mkdir(exist_ok=True)
pe._write_trajectory(est, truth, aligned.start_ns, out / "trajectory.csv"); mark("trajectory.csv")
pe._plots(est, aligned, robot, truth, health, out); mark("plots (overview.png)")
pe._plots(est, aligned, robot, truth, health, out); mark("  the plots again")
previous = 0.0
for name, at in rows:
    print(f"| {name} | {at - previous:.3f} |")
    previous = at
print(f"| total (teardown not included) | {rows[-1][1]:.3f} |")
"""


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(command: list[str], env: dict[str, str], cwd: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one fresh process running `command` (it must succeed)."""
    cpu, start = _cpu(), time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, env=env, cwd=cwd)
    return time.perf_counter() - start, _cpu() - cpu


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="rounds (default 7)")
    parser.add_argument("--pyc", action="store_true", help="with Python's bytecode caches")
    parser.add_argument("--tree", action="append", type=Path, default=[],
                        help="another slipcli checkout to time beside this one")  # fmt: skip
    parser.add_argument("--log", type=Path, default=ROOT / "sample_logs" / "paper.csv")
    parser.add_argument("--no-floors", action="store_true", help="only the slipcli commands")
    parser.add_argument("--stages", action="store_true", help="one estimate, step by step")
    args = parser.parse_args()

    env = {**os.environ, "MPLBACKEND": "Agg"}
    trees = [ROOT, *[t.resolve() for t in args.tree]]
    work = Path(tempfile.mkdtemp(prefix="bench_startup_"))
    if args.pyc:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
    try:
        log = work / args.log.name
        shutil.copyfile(args.log, log)
        if args.stages:
            stage_env = {**env, "PYTHONPATH": str(ROOT)}
            command = [sys.executable, "-c", STAGES, str(log), str(work / "stages")]
            quiet = subprocess.DEVNULL  # the untimed first run fills the caches
            subprocess.run(command, check=True, env=stage_env, cwd=work, stdout=quiet)
            print(f"load average before: {_load()}")
            print("| step | CPU s |\n|---|---|", flush=True)
            subprocess.run(command, check=True, env=stage_env, cwd=work)
            print(f"load average after: {_load()}")
            return
        commands: dict[str, tuple[list[str], dict[str, str]]] = {}
        if not args.no_floors:
            for name, code in FLOORS.items():  # ended as slipcli ends: no teardown
                code = f"{code}\nimport os\nos._exit(0)"
                commands[f"floor: {name}"] = ([sys.executable, "-c", code], env)
        for i, tree in enumerate(trees):
            tree_env = {**env, "PYTHONPATH": str(tree)}
            label = "" if i == 0 else f" [{tree}]"
            slipcli = [sys.executable, "-m", "slipcli"]
            out = work / f"out{i}"
            commands[f"slipcli --help{label}"] = ([*slipcli, "--help"], tree_env)
            commands[f"slipcli info {log.name}{label}"] = ([*slipcli, "info", str(log)], tree_env)
            estimate = [*slipcli, "estimate", str(log), "--out", str(out), "--force"]
            commands[f"slipcli estimate {log.name}{label}"] = (estimate, tree_env)
        print(f"python {sys.version.split()[0]} at {sys.executable}")
        print(
            "bytecode caches: "
            + ("written and used (--pyc)" if args.pyc else
               "PYTHONDONTWRITEBYTECODE=" + os.environ.get("PYTHONDONTWRITEBYTECODE", "unset"))
        )  # fmt: skip
        print(f"load average before: {_load()} (1/5/15 min, {os.cpu_count()} cores)")
        for command, command_env in commands.values():  # untimed: numba's cache filled
            run(command, command_env, work)  # (a tree's first estimate compiles), and --pyc's
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
        for _ in range(args.repeat):
            for name, (command, command_env) in commands.items():
                times[name].append(run(command, command_env, work))
        print(f"load average after: {_load()}")
        width = max(map(len, commands))
        print(f"{'':{width}}  wall median (fastest)   CPU median   ({args.repeat} rounds)")
        for name, runs in times.items():
            wall = statistics.median(r[0] for r in runs)
            fastest = min(r[0] for r in runs)
            cpu = statistics.median(r[1] for r in runs)
            print(f"{name:{width}}  {wall:6.2f} s ({fastest:5.2f} s)     {cpu:6.2f} s")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
