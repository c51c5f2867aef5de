"""Every method and baseline on the shared real logs (issue 14): real robots, real rates.

The logs are not in the project (only small excerpts are, in tests/data/real/); point
--real at the shared folder that holds `frictionmaps-ds5/` and `borealtc-husky/`. The robot
files are the project's own (tests/data/real/): physical constants and column mapping only,
no estimator or noise keys, so every setting is what slipcli picks from the log.

DS5 segments have a lidar pose path as truth and one VO pose a second (straightened, see
../shared/real/README.md): position RMSE vs truth [mm] for each method and baseline, the
best VO-fused method's ratio to vo_reset, and the health findings. The Husky logs have no
position reference: distance estimated vs the wheels' and the findings.

DS5's IMU (imuData.csv, 18 Hz, in g) is not in the as-slipcli CSVs: each DS5 segment runs
again (`+imu`, kalman and smoothed only) with it attached as a user would map it: forward
is -ay (the board is mounted sideways: -ay correlates 0.80 with the wheels' acceleration,
ax 0.10), times g, stamps on the VESC's clock, bias its median while the wheels stood.

Run: python bench/bench_real.py [--real ../shared/real]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

from slipcli.estimation.methods import Method
from slipcli.estimation.run import estimate
from slipcli.evaluation.health import check_health
from slipcli.evaluation.metrics import baseline_tracks, compute_metrics
from slipcli.logs import open_log
from slipcli.logs.align import align
from slipcli.logs.convert import imu_track, row_wheel_speed_mps
from slipcli.robot import load_robot

HERE = Path(__file__).resolve().parent.parent
ROBOTS = HERE / "tests" / "data" / "real"
DS5 = ("ds5_seg0.csv", "ds5_seg2.csv", "ds5_seg3.csv")
HUSKY = ("asphalt_pro_01.csv", "ice_pro_01.csv.gz")
FUSED = (Method.B, Method.KALMAN, Method.SMOOTHED)
G_MPS2 = 9.80665


def _ds5_imu(raw: Path) -> tuple[np.ndarray, np.ndarray]:
    """(time [s] on the as-slipcli clock: VESC core stamps less the first, forward specific
    force [m/s^2] = -ay g) of DS5's IMU."""
    import pandas as pd

    core = pd.read_csv(raw / "coreData.csv", index_col=0)
    imu = pd.read_csv(raw / "imuData.csv", index_col=0)
    seconds = (imu.s - core.s.iloc[0]).to_numpy(dtype=float)
    t = seconds + (imu.ns - core.ns.iloc[0]).to_numpy(dtype=float) * 1e-9
    return t, -imu.ay.to_numpy() * G_MPS2


def _with_imu(log, robot, imu_t: np.ndarray, imu_ax: np.ndarray):
    """`log` with the IMU readings inside its span attached (bias: logs.convert.imu_track)."""
    keep = (imu_t >= log.time_s[0]) & (imu_t <= log.time_s[-1])
    t = imu_t[keep]
    speed = np.interp(t, log.time_s, row_wheel_speed_mps(log, robot))
    warnings: list[str] = []
    imu = imu_track(t, imu_ax[keep], None, speed, log.source, warnings)
    return dataclasses.replace(log, imu=imu, warnings=log.warnings + tuple(warnings))


def _run(log_path: Path, robot_path: Path, imu: tuple | None = None) -> list[str]:
    robot = load_robot(robot_path)
    log = open_log(log_path, robot)
    name = log_path.name
    if imu is not None:
        log, name = _with_imu(log, robot, *imu), log_path.name + "+imu"
    aligned = align(log, robot)
    rows = []
    for method in Method:
        if method is not Method.A and aligned.vo is None:
            continue
        if imu is not None and method not in (Method.KALMAN, Method.SMOOTHED):
            continue  # the IMU is used by these two only
        start = time.perf_counter()
        est = estimate(aligned, robot, method)
        seconds = time.perf_counter() - start
        health = check_health(est, aligned, robot)
        findings = ",".join(k for k, bad in health.flags.items() if bad) or "none"
        if aligned.truth is None:
            wheels_m = float(abs(est.x_wo_m[-1] - est.x_wo_m[0]))
            rows.append(
                f"{name:20s} {method.value:9s} distance {abs(est.x_m[-1]):9.1f} m"
                f" (wheels {wheels_m:.1f} m)  findings {findings}  {seconds:.2f} s"
            )
            continue
        tracks = compute_metrics(est, aligned, baseline_tracks(est, aligned, robot))
        rmse = {k: v["rmse_m"] * 1e3 for k, v in tracks["position"]["tracks"].items()}
        cells = "  ".join(f"{k} {v:8.0f}" for k, v in rmse.items())
        ratio = ""
        if method in FUSED:
            ratio = f"  x vo_reset {rmse['estimate'] / rmse['vo_reset']:.2f}"
        if "imu_accel_mps2_per_rthz" in est.noise:
            ratio += f"  imu {est.noise['imu_accel_mps2_per_rthz']:.3g} m/s^2/rtHz"
        rows.append(f"{name:20s} {method.value:9s} {cells}{ratio}  findings {findings}")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=HERE.parent / "shared" / "real")
    args = parser.parse_args()
    ds5 = args.real / "frictionmaps-ds5" / "as-slipcli"
    husky = args.real / "borealtc-husky"
    print("position RMSE vs the lidar pose path [mm] (DS5); distance (Husky, no reference)")
    imu = _ds5_imu(ds5.parent)
    for name in DS5:
        print("\n".join(_run(ds5 / name, ROBOTS / "robot_ds5.yaml")))
        print("\n".join(_run(ds5 / name, ROBOTS / "robot_ds5.yaml", imu)))
    for name in HUSKY:
        print("\n".join(_run(husky / name, ROBOTS / "robot_husky.yaml")))


if __name__ == "__main__":
    main()
