"""Planar accuracy (issue 15): 2-D position and heading RMSE on varied simulated runs with
turns, against wheel odometry and wheel odometry reset at each VO pose.

Scenarios figure8, square and skid_turns; terrains alumina and concrete; VO every 0.5-2 s
with 2-10 mm noise and dropouts; with and without the gyro; the robot's F_dr_hat 20 % low;
the default robot file (chi = 1 and no turning resistance, also for skid-steer runs: the
user has not fitted them). Seeds 700+ are used by no test and tuned no default.

Tracks: `B` (causal planar layer over B), `B+smooth` (B's distance with the planar smoother:
the best VO-fused track until `smoothed` is merged; `smoothed` is scored too when it
exists), `wheel+smooth` (wheel odometry's distance with the same planar smoother: no force
model, the fair offline baseline), `wheel_odometry`, `vo_reset`.

`--extra`: a second set, seeds 900+, VO at 0.2, 1 or 5 Hz with 1-20 mm
noise and 0 or 30 % dropouts, a true F_dr of 16 or 20 N (the robot file 20 % low).

Run: python bench/bench_planar.py [--runs N] [--extra]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from slipcli.estimation.planar import heading_of, planar_layer
from slipcli.estimation.run import Method, estimate, observe
from slipcli.evaluation.planar import PlanarScored, planar_errors, planar_tracks, planar_truth
from slipcli.logs.align import align
from slipcli.logs.convert import log_from_columns
from slipcli.pipeline import SimulateOptions, simulate_columns
from slipcli.robot import Robot, with_overrides

FDR_FACTOR = 0.8  # the robot file's F_dr over the true mean


def runs(count: int) -> list[tuple[str, SimulateOptions, bool]]:
    out = []
    scen = ("figure8", "square", "skid_turns")
    terrains = ("alumina", "concrete")
    rates = (0.5, 1.0, 2.0)
    noises = (0.002, 0.005, 0.01)
    for i in range(count):
        opts = SimulateOptions(
            scenario=scen[i % 3],
            seed=700 + i,
            terrain=terrains[(i // 3) % 2],
            vo_rate_hz=rates[(i // 2) % 3],
            vo_noise_m=noises[(i // 5) % 3],
            vo_dropout=0.1 if i % 4 == 3 else 0.0,
        )
        gyro = i % 2 == 0
        out.append((f"{opts.scenario}-{opts.terrain}-{i}{'-g' if gyro else ''}", opts, gyro))
    return out


def extra_runs(count: int) -> list[tuple[str, SimulateOptions, bool]]:
    out = []
    scen = ("figure8", "square", "skid_turns")
    for i in range(count):
        opts = SimulateOptions(
            scenario=scen[i % 3],
            seed=900 + i,
            terrain=("concrete", "alumina")[(i // 3) % 2],
            vo_rate_hz=(0.2, 1.0, 5.0)[(i // 6) % 3],
            vo_noise_m=(0.001, 0.005, 0.02)[(i // 2) % 3],
            vo_dropout=0.3 if i % 5 == 4 else 0.0,
            fdr_n=16.0 if i % 2 else 20.0,
        )
        gyro = (i // 3) % 4 < 2
        out.append((f"x-{opts.scenario}-{opts.terrain}-{i}{'-g' if gyro else ''}", opts, gyro))
    return out


def smooth_layer(a, robot, along, est, left, right):
    speeds = (left.wheel_speed_mps, right.wheel_speed_mps)
    head = heading_of(a, robot, *speeds, fused_vo=True, smooth=True)
    return planar_layer(a, robot, head, along, est.start_index, fused_vo=True, smooth=True)


def score(name: str, opts: SimulateOptions, gyro: bool) -> dict[str, tuple[float, float]]:
    cols = simulate_columns(opts)
    if not gyro:
        cols.pop("imu_wz")
    robot = with_overrides(Robot(), driving_resistance_n=FDR_FACTOR * opts.fdr_n)
    a = align(log_from_columns(name, robot, cols), robot)
    est = estimate(a, robot, Method.B)
    left, right = observe(a, robot)
    truth = planar_truth(est, a)
    tracks = {t.name: t for t in planar_tracks(est, a, robot)}
    tracks["B"] = tracks.pop("estimate")
    sm = smooth_layer(a, robot, est.x_m, est, left, right)
    tracks["B+smooth"] = PlanarScored("B+smooth", sm.x_m, sm.y_m, sm.yaw_rad)
    wh = smooth_layer(a, robot, est.x_wo_m, est, left, right)
    tracks["wheel+smooth"] = PlanarScored("wheel+smooth", wh.x_m, wh.y_m, wh.yaw_rad)
    for method in [m for m in Method if m.value in ("kalman", "smoothed")]:
        p = estimate(a, robot, method).planar
        tracks[method.value] = PlanarScored(method.value, p.x_m, p.y_m, p.yaw_rad)
    out = {}
    for key, tr in tracks.items():
        e = planar_errors(tr, truth)
        out[key] = (e["position"]["rmse_m"] * 1e3, float(np.degrees(e["heading"]["rmse_rad"])))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=12)
    ap.add_argument("--extra", action="store_true", help="the second set (extra_runs)")
    args = ap.parse_args()
    table = {}
    t0 = time.perf_counter()
    for name, opts, gyro in (extra_runs if args.extra else runs)(args.runs):
        table[name] = score(name, opts, gyro)
    names = list(next(iter(table.values())))
    print("2-D position RMSE [mm] / heading RMSE [deg] vs truth")
    print(f"{'run':28s}" + "".join(f"{n:>21s}" for n in names))
    for run, row in table.items():
        print(f"{run:28s}" + "".join(f"{row[n][0]:11.1f} /{row[n][1]:7.3f}" for n in names))
    med = {n: [statistics.median(r[n][i] for r in table.values()) for i in (0, 1)] for n in names}
    print(f"{'median':28s}" + "".join(f"{med[n][0]:11.1f} /{med[n][1]:7.3f}" for n in names))
    for best in [n for n in ("smoothed", "B+smooth", "wheel+smooth", "B") if n in names]:
        wins = sum(r[best][0] < r["vo_reset"][0] for r in table.values())
        head = sum(r[best][1] < r["wheel_odometry"][1] for r in table.values())
        print(
            f"{best}: 2-D position below vo_reset's in {wins}/{len(table)} runs, heading RMSE"
            f" below wheel odometry's in {head}/{len(table)}"
        )
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
