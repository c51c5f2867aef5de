"""A one-hour 1 kHz log with truth, for benchmarks: the stop-and-go run repeated end to end.

The run starts and ends parked, so repeating it (time, angles and truth position carried
over) is a physically valid log; simulating an hour directly would take minutes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slipcli.pipeline import SimulateOptions, simulate_columns
from slipcli.report.files import write_table

CONTINUED = ("enc_l", "enc_r", "gt_x", "vo_x")


def hour_columns(duration_s: float = 3600.0) -> dict[str, np.ndarray]:
    base = simulate_columns(SimulateOptions(scenario="stop_and_go", seed=2))
    period = base["t"][-1] + 1e-3
    reps = int(np.ceil(duration_s / period))
    parts: dict[str, list[np.ndarray]] = {k: [] for k in base}
    offsets = {k: 0.0 for k in CONTINUED}
    for i in range(reps):
        for k, v in base.items():
            if k == "t":
                parts[k].append(v + i * period)
            elif k in CONTINUED:
                parts[k].append(v + offsets[k])
            else:
                parts[k].append(v)
        for k in CONTINUED:
            offsets[k] += base["gt_x" if k == "vo_x" else k][-1]
    n = int(round(duration_s * 1000))
    return {k: np.concatenate(v)[:n] for k, v in parts.items()}


def hour_csv(path: Path, duration_s: float = 3600.0) -> Path:
    """Write (once) and return the benchmark CSV."""
    if not path.exists():
        write_table(hour_columns(duration_s), path)
    return path


def time_estimate(log: Path, out_root: Path, repeat: int) -> str:
    """Run `slipcli estimate LOG` end to end `repeat` times in fresh processes; a summary line
    with the median wall time and the children's peak RSS."""
    import resource
    import statistics
    import subprocess
    import sys
    import time

    walls = []
    for i in range(repeat):
        start = time.perf_counter()
        command = [
            sys.executable,
            "-m",
            "slipcli",
            "estimate",
            str(log),
            "--out",
            str(out_root / f"out{i}"),
        ]
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - start)
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return (
        f"median {statistics.median(walls):.1f} s (runs: {', '.join(f'{w:.1f}' for w in walls)}),"
        f" peak RSS {peak_mb:.0f} MB"
    )
