"""Every array estimate() returns, for A, B, kalman and smoothed on many logs, saved to compare
a change with the code before it (issue 12: speed changes must leave the results equal).

Run: python bench/same_outputs.py dump OUT.pkl [--hour-min 10] [--planar 18] [--extra 12]
     python bench/same_outputs.py compare BEFORE.pkl AFTER.pkl
"dump" runs the first minutes of the hour log (bench/hour_log.py) and bench_planar.py's runs
(with and without a gyro); "compare" prints the arrays that differ (np.array_equal, NaN
equal to NaN) and those whose sign bits differ (a zero's sign, which == does not see).
For "before", export the old tree (git archive COMMIT slipcli bench | tar -x -C DIR) and
run this script with PYTHONPATH=DIR.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_planar import extra_runs, runs  # noqa: E402
from hour_log import hour_columns  # noqa: E402

from slipcli.estimation.run import Method, estimate  # noqa: E402
from slipcli.logs.align import align  # noqa: E402
from slipcli.logs.convert import log_from_columns  # noqa: E402
from slipcli.pipeline import simulate_columns  # noqa: E402
from slipcli.robot import Robot  # noqa: E402


def _arrays(obj, name: str, out: dict[str, np.ndarray], depth: int = 0) -> None:
    """The arrays and numbers in obj (dataclasses, dicts, tuples), by dotted name."""
    if isinstance(obj, np.ndarray):
        out[name] = obj
    elif isinstance(obj, float | int) and not isinstance(obj, bool):
        out[name] = np.asarray(obj)
    elif depth > 4:
        return
    elif dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            _arrays(getattr(obj, f.name), f"{name}.{f.name}", out, depth + 1)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _arrays(v, f"{name}[{k}]", out, depth + 1)
    elif isinstance(obj, tuple | list):
        for i, v in enumerate(obj):
            _arrays(v, f"{name}[{i}]", out, depth + 1)


def dump(path: Path, hour_min: float, planar: int, extra: int) -> None:
    robot = Robot()
    logs = []
    if hour_min > 0:
        n = int(hour_min * 60_000)
        logs.append(("hour", {k: v[:n] for k, v in hour_columns().items()}))
    for name, opts, gyro in runs(planar) + extra_runs(extra):
        cols = simulate_columns(opts)
        if not gyro:
            cols.pop("imu_wz")
        logs.append((name, cols))
    out: dict[str, np.ndarray] = {}
    for name, cols in logs:
        aligned = align(log_from_columns(name, robot, cols), robot)
        for method in Method:
            _arrays(estimate(aligned, robot, method), f"{name}/{method.value}", out)
    with path.open("wb") as f:
        pickle.dump(out, f)
    print(f"{len(out)} arrays from {len(logs)} logs x {len(Method)} methods -> {path}")


def compare(before: Path, after: Path) -> int:
    with before.open("rb") as f:
        a = pickle.load(f)
    with after.open("rb") as f:
        b = pickle.load(f)
    names = sorted(set(a) | set(b))
    missing = [k for k in names if k not in a or k not in b]
    both = [k for k in names if k in a and k in b]
    unequal = [
        k
        for k in both
        if a[k].shape != b[k].shape
        or not np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f")
    ]
    sign = [
        k
        for k in both
        if k not in unequal
        and a[k].dtype.kind == "f"
        and not np.array_equal(np.signbit(a[k]), np.signbit(b[k]))
    ]
    print(f"{len(both)} arrays compared")
    for label, names_ in (("missing on one side", missing), ("unequal", unequal),
                          ("equal, but a zero's sign differs", sign)):  # fmt: skip
        shown = ", ".join(names_[:8]) + (f" ... ({len(names_)})" if len(names_) > 8 else "")
        print(f"{label}: {shown or 'none'}")
    return 1 if missing or unequal else 0


def main() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out", type=Path)
    d.add_argument("--hour-min", type=float, default=10.0)
    d.add_argument("--planar", type=int, default=18)
    d.add_argument("--extra", type=int, default=12)
    c = sub.add_parser("compare")
    c.add_argument("before", type=Path)
    c.add_argument("after", type=Path)
    args = parser.parse_args()
    if args.command == "dump":
        dump(args.out, args.hour_min, args.planar, args.extra)
    else:
        sys.exit(compare(args.before, args.after))


if __name__ == "__main__":
    main()
