"""`slipcli simulate`."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import click

from slipcli.cli.common import force_option, robot_option
from slipcli.sim.names import SCENARIOS, TERRAINS

LONG_SIM_SAMPLES = 60_000  # show simulate's progress bar beyond 60 s simulated (~8 s)


@contextlib.contextmanager
def _sim_progress():
    """`simulate`'s progress(done, total) callback: a bar on a terminal for long runs."""
    bar = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None and total >= LONG_SIM_SAMPLES:
            bar = click.progressbar(length=total, label="simulating", file=sys.stderr)
            bar.__enter__()
        if bar is not None:
            bar.update(done - bar.pos)

    try:
        yield progress if sys.stderr.isatty() else None
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)


@click.command(short_help="Simulate a log with known truth (eqs. (1)-(5) of the paper).")
@click.argument("out", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--scenario",
    type=click.Choice(SCENARIOS),
    default="paper",
    show_default=True,
    help="Straight: paper (Sec. V run), stop_and_go (five drive-stop cycles), long (random"
    " drive). With turns (planar truth gt_y, gt_yaw): figure8 (two circles), square (four"
    " sides, turns in place), skid_turns (skid-steer arcs and turns).",
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Random seed (VO noise, profile), 0 to 2^32-1.",
)
@click.option(
    "--terrain",
    type=click.Choice(sorted(TERRAINS)),
    default="alumina",
    show_default=True,
    help="Ground: alumina (the paper's loose balls, large slip) or concrete (firm).",
)
@click.option(
    "--fdr",
    "fdr_n",
    type=float,
    default=16.0,
    show_default=True,
    help="Mean driving resistance [N].",
)
@click.option(
    "--fdr-amplitude",
    "fdr_amplitude_n",
    type=float,
    default=0.5,
    show_default=True,
    help="Amplitude of F_dr's slow variation around its mean [N].",
)
@click.option(
    "--fdr-speed-coeff",
    "fdr_speed_coeff_ns_per_m",
    type=float,
    default=0.0,
    show_default=True,
    help="Speed-dependent resistance: F_dr += coeff * |V| [N s/m].",
)
@click.option(
    "--duration",
    "duration_s",
    type=float,
    default=None,
    help="Duration of the long scenario, 15 to 3600 s. Default: 300.",
)
@click.option(
    "--vo-rate",
    "vo_rate_hz",
    type=float,
    default=1.0,
    show_default=True,
    help="VO poses per second, 0 (none) to 1000.",
)
@click.option(
    "--vo-noise", "vo_noise_m", type=float, default=0.003, show_default=True, help="VO noise [m]."
)
@click.option(
    "--vo-dropout",
    type=float,
    default=0.0,
    show_default=True,
    help="Probability that a VO pose is missing.",
)
@robot_option
@force_option
def simulate(out: Path, robot_path, force, **options) -> None:
    """Simulate a log with known truth (the plant of eqs. (1)-(5)) into OUT.

    OUT ends in .csv, .csv.gz or .parquet (truth columns gt_x, gt_v, gt_slip_l, gt_slip_r,
    gt_fdr), or .mcap (ROS 2: /joint_states, /vo/odom, truth on /ground_truth/odom, and
    the planar scenarios' gyro on /imu/data).

    Example:

        slipcli simulate run.csv --scenario paper --seed 1
    """
    from slipcli.pipeline import SimulateOptions, run_simulate
    from slipcli.robot import load_robot

    robot = load_robot(robot_path) if robot_path else None
    inputs = [robot_path] if robot_path else []
    with _sim_progress() as progress:
        cols = run_simulate(
            out, SimulateOptions(**options), robot, force, progress=progress, inputs=inputs
        )
    seconds = cols["t"][-1] - cols["t"][0]
    click.echo(f"wrote {out}: {cols['t'].size} samples, {seconds:.1f} s, {options['scenario']}")
