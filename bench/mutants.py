"""Mutate each shared estimator constant and report which test catches it (issue 18).

Each mutant is one exact text replacement in a copy of the tree (the numba cache copied
with it, so only the edited module recompiles); the estimator's tests then run against
the copy with `pytest -x`, and the first failing test is the one that catches it. A
mutant no test fails "survives": that constant is not held by any test.

Run: python bench/mutants.py [--only ID ...] [--list] [--timeout 1800]
(about 1-3 min per mutant on a quiet machine; a survivor runs every listed test file.)
A mutant in ARGUED is expected to survive: the estimate does not depend on that constant
over the mutated range (measured; the reason is in ARGUED).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Estimator tests first (fast, closest to the constants), then the slower users.
TESTS = (
    "tests/test_constants.py",
    "tests/test_sre_rest.py",
    "tests/test_creep.py",
    "tests/test_estimator.py",
    "tests/test_kalman.py",
    "tests/test_baselines.py",
    "tests/test_properties.py",
    "tests/test_planar.py",
    "tests/test_health.py",
    "tests/test_metrics.py",
    "tests/test_real.py",
    "tests/test_tune.py",
)

# (id, file, exact text, replacement): the text must occur exactly once in the file.
E = "slipcli/estimation/"
MUTANTS: tuple[tuple[str, str, str, str], ...] = (
    ("MIN_UPDATE_STEPS=5", E + "sre.py", "MIN_UPDATE_STEPS = 10", "MIN_UPDATE_STEPS = 5"),
    ("MIN_UPDATE_STEPS=20", E + "sre.py", "MIN_UPDATE_STEPS = 10", "MIN_UPDATE_STEPS = 20"),
    ("START_FORCE_SHARE=0.25", E + "sre.py", "START_FORCE_SHARE = 0.5", "START_FORCE_SHARE = 0.25"),
    ("START_FORCE_SHARE=1.0", E + "sre.py", "START_FORCE_SHARE = 0.5", "START_FORCE_SHARE = 1.0"),
    (
        "FDR_GAIN_INTERVAL_S=0.5",
        E + "iso.py",
        "FDR_GAIN_INTERVAL_S = 1.0",
        "FDR_GAIN_INTERVAL_S = 0.5",
    ),
    (
        "FDR_GAIN_INTERVAL_S=2",
        E + "iso.py",
        "FDR_GAIN_INTERVAL_S = 1.0",
        "FDR_GAIN_INTERVAL_S = 2.0",
    ),
    ("NOISE_WINDOW=5", E + "iso.py", "NOISE_WINDOW = 10", "NOISE_WINDOW = 5"),
    ("NOISE_WINDOW=20", E + "iso.py", "NOISE_WINDOW = 10", "NOISE_WINDOW = 20"),
    (
        "no model prior",
        E + "iso.py",
        "return (prior_m2 + seen * mean_m2) / (1.0 + seen)",
        "return mean_m2",
    ),
    (
        "QUANTUM_FLOOR_RAD=1e-5",
        E + "dfo.py",
        "QUANTUM_FLOOR_RAD = 1e-6",
        "QUANTUM_FLOOR_RAD = 1e-5",
    ),
    (
        "QUANTUM_FLOOR_RAD=1e-8",
        E + "dfo.py",
        "QUANTUM_FLOOR_RAD = 1e-6",
        "QUANTUM_FLOOR_RAD = 1e-8",
    ),
    (
        "still threshold x2",
        E + "dfo.py",
        "return r_over_g_m * quantum_rad / tau_s",
        "return 2 * r_over_g_m * quantum_rad / tau_s",
    ),
    (
        "still threshold x0.5",
        E + "dfo.py",
        "return r_over_g_m * quantum_rad / tau_s",
        "return 0.5 * r_over_g_m * quantum_rad / tau_s",
    ),
    (
        "creep band default 0.75",
        "slipcli/robot.py",
        "coulomb_creep_rad_s: float = 1.5",
        "coulomb_creep_rad_s: float = 0.75",
    ),
    (
        "creep band default 3",
        "slipcli/robot.py",
        "coulomb_creep_rad_s: float = 1.5",
        "coulomb_creep_rad_s: float = 3.0",
    ),
    (
        "creep band ignored in observer",
        E + "dfo.py",
        "float(max(still_mps, creep_mps) / plant.r_over_g_m),",
        "float(still_mps / plant.r_over_g_m),",
    ),
    (
        "VO weight = 1 (no interpolation at t_vo)",
        E + "run.py",
        "vo_weight = np.where(vo_index > 0, (vo_time - t[np.maximum(vo_index - 1, 0)]) / dt, 1.0)",
        "vo_weight = np.ones(vo_time.size)",
    ),
    (
        "VO weight x0.9",
        E + "run.py",
        "(vo_time - t[np.maximum(vo_index - 1, 0)]) / dt, 1.0)",
        "0.9 * (vo_time - t[np.maximum(vo_index - 1, 0)]) / dt, 1.0)",
    ),
    ("ZUPT_MIN_MPS=1e-4", E + "run.py", "ZUPT_MIN_MPS = 1e-3", "ZUPT_MIN_MPS = 1e-4"),
    ("ZUPT_MIN_MPS=1e-2", E + "run.py", "ZUPT_MIN_MPS = 1e-3", "ZUPT_MIN_MPS = 1e-2"),
    (
        "kalman v0 prior std at rest x10",
        E + "run.py",
        "v0_std_mps=1e-3 if",
        "v0_std_mps=1e-2 if",
    ),
    (
        "kalman F_dr prior share 0.3 -> 0.03",
        E + "run.py",
        "fdr0_std_n=max(0.3 * fdr0,",
        "fdr0_std_n=max(0.03 * fdr0,",
    ),
    (
        "kalman rest speed = 10 epsilon",
        E + "run.py",
        "rest_speed_mps=est.epsilon_mps,",
        "rest_speed_mps=10 * est.epsilon_mps,",
    ),
    ("SEGMENT_S=0.04", E + "kalman.py", "SEGMENT_S = 0.02", "SEGMENT_S = 0.04"),
    ("SEGMENT_S=0.01", E + "kalman.py", "SEGMENT_S = 0.02", "SEGMENT_S = 0.01"),
    ("TUNE_POSES=30", E + "kalman.py", "TUNE_POSES = 120", "TUNE_POSES = 30"),
    ("TUNE_MIN_S=12", E + "kalman.py", "TUNE_MIN_S = 120.0", "TUNE_MIN_S = 12.0"),
    ("VO_FRAME_STD_M=0.01", E + "kalman.py", "VO_FRAME_STD_M = 10.0", "VO_FRAME_STD_M = 0.01"),
    ("SLIP_TIME_S=1", E + "fusion.py", "SLIP_TIME_S = 10.0", "SLIP_TIME_S = 1.0"),
    (
        "PRIOR_DECADES vo 0.3 -> 3",
        E + "fusion.py",
        'PRIOR_DECADES = {"vo_std_m": 0.3}',
        'PRIOR_DECADES = {"vo_std_m": 3.0}',
    ),
    (
        "PRIOR_DEFAULT_DECADES=0.1",
        E + "fusion.py",
        "PRIOR_DEFAULT_DECADES = 1.0",
        "PRIOR_DEFAULT_DECADES = 0.1",
    ),
    ("MIN_CHORD_M=1e-2", E + "planar.py", "MIN_CHORD_M = 1e-4", "MIN_CHORD_M = 1e-2"),
    ("MIN_CHORD_M=0", E + "planar.py", "MIN_CHORD_M = 1e-4", "MIN_CHORD_M = 0.0"),
)

# Mutants expected to survive: the behaviour does not depend on the constant over the
# mutated range, measured in-process (the constant patched, kalman and smoothed rmse
# against truth on simulated runs; house branch report, issue 18). A survivor listed here
# is reported as "survives (argued)"; one not listed is a gap.
ARGUED = {
    "kalman v0 prior std at rest x10": "x within 1e-8 m on 10 runs that start at rest (ZUPTs"
    " and wheel speed fix V at once); with start: rest forced on a moving log x10 is better",
    "kalman rest speed = 10 epsilon": "10 eps: rmse 8 of 14 runs better, 6 worse (-54 %"
    " .. +25 %); 0.1 eps and no bound as mixed; only no rest at all loses on all 10",
    "MIN_CHORD_M=1e-2": "a 0/0 guard: 1e-4 m, 1e-2 m or always the heading give planar rmse"
    " within 0.1 mm on figure8, square, skid_turns; 0 is caught",
}
assert set(ARGUED) <= {m[0] for m in MUTANTS}


def _copy_tree(dest: Path) -> None:
    for name in ("slipcli", "tests", "sample_logs"):
        shutil.copytree(ROOT / name, dest / name, symlinks=True, copy_function=shutil.copy2)
    shutil.copy2(ROOT / "pyproject.toml", dest / "pyproject.toml")


def _mutate(tree: Path, path: str, old: str, new: str) -> None:
    file = tree / path
    text = file.read_text()
    if text.count(old) != 1:
        raise SystemExit(f"{path}: {old!r} occurs {text.count(old)} times, not once")
    file.write_text(text.replace(old, new))


def run_mutant(mutant: tuple[str, str, str, str], timeout_s: float) -> tuple[str, float]:
    """(the first failing test, or 'SURVIVED' / 'TIMEOUT', seconds) for one mutant."""
    _, path, old, new = mutant
    with tempfile.TemporaryDirectory(prefix="slipcli-mutant-") as tmp:
        tree = Path(tmp)
        _copy_tree(tree)
        _mutate(tree, path, old, new)
        env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")
        env.pop("NUMBA_DISABLE_JIT", None)
        tests = [t for t in TESTS if (tree / t).exists()]
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]
        start = time.perf_counter()
        try:
            proc = subprocess.run(
                cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout_s
            )
        except subprocess.TimeoutExpired:
            return "TIMEOUT", time.perf_counter() - start
        seconds = time.perf_counter() - start
        if proc.returncode == 0:
            return ("survives (argued)" if mutant[0] in ARGUED else "SURVIVED"), seconds
        failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", proc.stdout, flags=re.M)
        return (failed[0] if failed else f"exit {proc.returncode}"), seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="mutant ids to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutants and stop")
    parser.add_argument("--timeout", type=float, default=1800.0, help="seconds per mutant")
    args = parser.parse_args()
    chosen = [m for m in MUTANTS if not args.only or m[0] in args.only]
    if args.list:
        for m in chosen:
            print(f"{m[0]:45s} {m[1]}")
        return
    print("| mutant | file | caught by | s |\n|---|---|---|---|", flush=True)
    for m in chosen:
        caught, seconds = run_mutant(m, args.timeout)
        print(f"| {m[0]} | {m[1]} | {caught} | {seconds:.0f} |", flush=True)


if __name__ == "__main__":
    main()
