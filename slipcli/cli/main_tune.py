"""`slipcli tune-fdr`."""

from __future__ import annotations

from pathlib import Path

import click

from slipcli.choices import TUNE_MODELS, TUNE_REFERENCES
from slipcli.cli.common import (
    force_option,
    json_option,
    out_option,
    robot_option,
    skip_damaged_option,
)
from slipcli.estimation.methods import Method


@click.command("tune-fdr")
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@robot_option
@click.option(
    "--reference",
    type=click.Choice(TUNE_REFERENCES),
    default=None,
    help="Position reference. Default: truth columns if present, else VO poses.",
)
@click.option(
    "--model",
    type=click.Choice(TUNE_MODELS),
    default="constant",
    show_default=True,
    help="linear: F_dr = a + b |V|.",
)
@click.option(
    "--method",
    type=click.Choice([m.value for m in Method]),
    default="A",
    show_default=True,
    help="Estimator whose error is minimised (the one you will run).",
)
@click.option(
    "--torque-scale",
    is_flag=True,
    help="Also fit a gain on the torque input (needs logs with acceleration and braking).",
)
@click.option(
    "--turning",
    is_flag=True,
    help="Also fit the track width factor (from the heading) and the turning resistance"
    " (planar logs that turn).",
)
@click.option(
    "--write",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Write a robot file with the fitted value (keeps your file's comments).",
)
@out_option("FIRST_LOG.tune.slipcli/ (tune.json, tune.png)")
@force_option
@json_option("the result")
@skip_damaged_option
def tune_fdr(
    logs,
    robot_path,
    reference,
    model,
    method,
    torque_scale,
    turning,
    write,
    out_dir,
    force,
    as_json,
    read_options,
) -> None:
    """Fit the driving resistance F_dr for Estimation A from LOGS with a position reference.

    Several logs are fitted together (one terrain, one robot) and one by one.

    Example:

        slipcli tune-fdr run1.csv run2.mcap --robot my_robot.yaml --write tuned.yaml
    """
    from slipcli.pipeline import run_tune
    from slipcli.report.files import to_json

    result = run_tune(
        list(logs),
        robot_path,
        reference=reference,
        model=model,
        method=method,
        torque_scale=torque_scale,
        turning=turning,
        write=write,
        out_dir=out_dir,
        force=force,
        read_options=read_options,
    )
    if as_json:
        click.echo(to_json(result.report), nl=False)
        return
    r = result.report
    lines = [
        f"F_dr fit ({r['model']}, Estimation {r['method']}) against {r['reference']},"
        f" {len(r['runs'])} run(s): rmse {r['rmse_start_m']:.4g} -> {r['rmse_fit_m']:.4g} m"
    ]
    for name, f in r["fit"].items():
        lines.append(
            f"  {name} = {f['value']:.4g}  (95 % {f['low_95']:.4g} .. {f['high_95']:.4g};"
            f" started from {r['initial'][name]:.4g})"
        )
    for pair, c in r["correlation"].items():
        apart = r["separability"].get(pair)
        lines.append(
            f"  correlation {pair}: {c:.4f} (of the fitted values"
            + (f"; in the force balance {apart:.3f})" if apart is not None else ")")
        )
    for note in r["warnings"]:
        lines.append(f"  note: {note}")
    for run_ in r["runs"]:
        cross = run_["estimation_b_mean_fdr_n"]
        lines.append(
            f"  {run_['log']}: fit {', '.join(f'{v:.4g}' for v in run_['fit'].values())};"
            f" rmse {run_['rmse_before_m']:.4g} -> {run_['rmse_after_m']:.4g} m"
            + (f"; Estimation B settles at {cross:.4g} N" if cross is not None else "")
        )
    lines.append(
        f"  wrote {result.out_dir}/ (tune.json, tune.png)"
        + (f" and {result.written}" if result.written else "")
    )
    click.echo("\n".join(lines))
