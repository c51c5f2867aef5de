"""`slipcli info`."""

from __future__ import annotations

from pathlib import Path

import click

from slipcli.cli.common import json_option, robot_option, skip_damaged_option


@click.command()
@click.argument("log", type=click.Path(path_type=Path))
@robot_option
@json_option("the description")
@skip_damaged_option
def info(log: Path, robot_path, as_json, read_options) -> None:
    """Describe LOG: duration, topics or columns, and what feeds each slipcli input.

    For MCAP files and ROS 2 bags this reads only the summary (instant on large files).

    Example:

        slipcli info run.mcap --robot my_robot.yaml
    """
    from slipcli.logs.info import format_info, log_info
    from slipcli.report.files import to_json
    from slipcli.robot import load_robot

    described = log_info(log, load_robot(robot_path), read_options)
    click.echo(to_json(described) if as_json else format_info(described), nl=not as_json)
