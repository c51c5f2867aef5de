"""`slipcli robot show` and `slipcli robot check`."""

from __future__ import annotations

from pathlib import Path

import click

from slipcli.cli.common import _Failure, robot_option


@click.group()
def robot() -> None:
    """Robot files: show the effective parameters, check a file."""


@robot.command("show")
@robot_option
def robot_show(robot_path) -> None:
    """Print the effective robot file (defaults filled in) as YAML.

    Example:

        slipcli robot show > my_robot.yaml
    """
    from slipcli.robot import load_robot, render_robot

    click.echo(render_robot(load_robot(robot_path)), nl=False)


@robot.command("check")
@click.argument("file", type=click.Path(path_type=Path))
def robot_check(file: Path) -> None:
    """Validate the robot file FILE; prints OK or every problem, each with its line.

    Example:

        slipcli robot check my_robot.yaml
    """
    from slipcli.robot import RobotFileError, load_robot

    try:
        loaded = load_robot(file)
    except RobotFileError as exc:
        for problem in exc.problems[:-1]:
            click.echo(f"Error: {problem}", err=True)
        raise _Failure(exc.problems[-1], exc.exit_code) from None
    click.echo(f"{file}: OK ({loaded.name})")
