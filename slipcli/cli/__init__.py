"""The command line: a thin click layer over `slipcli.pipeline` and `slipcli.batch`.

One module per command group (`main_*.py`, evo's layout); `common.py` holds the group, the
one place where a SlipError becomes `Error: ...` and an exit code, and the shared options.
Each command imports its heavy modules inside its body, so `slipcli --help` and tab
completion load only click and a few small modules.
"""

from __future__ import annotations

import os
import sys

from slipcli.cli.common import cli
from slipcli.cli.main_batch import batch
from slipcli.cli.main_estimate import estimate
from slipcli.cli.main_info import info
from slipcli.cli.main_robot import robot
from slipcli.cli.main_simulate import simulate
from slipcli.cli.main_tune import tune_fdr

for _command in (estimate, simulate, info, batch, tune_fdr, robot):
    cli.add_command(_command)


def main() -> None:
    """The `slipcli` console script: the click group, exiting at once (no interpreter
    teardown) after an interrupt.
    """
    try:
        cli(prog_name="slipcli")
    except SystemExit as exc:
        if exc.code in (130, 143):
            # Interrupted: outputs are cleaned up and the message printed; skip the
            # interpreter's teardown of numba, pandas and matplotlib (0.5-2 s on a busy machine).
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(exc.code)
        raise
