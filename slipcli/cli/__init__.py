"""The command line: a thin click layer over `slipcli.pipeline` and `slipcli.batch`.

One module per command group (`main_*.py`, evo's layout); `common.py` holds the group, the
one place where a SlipError becomes `Error: ...` and an exit code, and the shared options.
Each command imports its heavy modules inside its body, so `slipcli --help` and tab
completion load only click and a few small modules.
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import os
import sys
import threading

from slipcli.cli.common import cli
from slipcli.cli.main_batch import batch
from slipcli.cli.main_estimate import estimate
from slipcli.cli.main_info import info
from slipcli.cli.main_robot import robot
from slipcli.cli.main_simulate import simulate
from slipcli.cli.main_tune import tune_fdr

for _command in (estimate, simulate, info, batch, tune_fdr, robot):
    cli.add_command(_command)


# The garbage collector's young generation is collected after this many new objects in the
# console script (Python's default: 700). A command's start-up builds about 170 000
# long-lived objects the collector tracks (numba's typing tables, matplotlib's and scipy's
# modules): at 700 the
# collector ran about 420 times during `estimate sample_logs/paper.csv`, three of them over
# the whole heap, 0.27 s of CPU; at 50000, 5 times, 0.07 s. Garbage in cycles waits longer
# (a few MB at most); the data of a drawn figure is freed without the collector.
GC_YOUNG_THRESHOLD = 50_000


def main() -> None:
    """The `slipcli` console script: the click group, then out of the process at once.

    Python's teardown after a command costs more than some commands: numba's and
    matplotlib's objects freed one by one took 0.3-0.5 s of CPU after a 3 s `estimate` of
    sample_logs/paper.csv (bench/bench_startup.py). So once the command is done (its files
    closed, its output printed) main() runs the exit handlers (atexit: coverage's data,
    temporary files) and ends the process with the command's exit code, as an ordinary exit
    would. After an interrupt (130, 143) it leaves without the exit handlers, as before.
    A command that left a thread running (none does) exits the ordinary way, joining it.
    The garbage collector runs less often in the console script (GC_YOUNG_THRESHOLD).
    """
    gc.set_threshold(GC_YOUNG_THRESHOLD, *gc.get_threshold()[1:])
    try:
        cli(prog_name="slipcli")
    except SystemExit as exc:
        if exc.code in (130, 143):
            # Interrupted: outputs are cleaned up and the message printed; skip the
            # interpreter's teardown of numba, pandas and matplotlib (0.5-2 s on a busy machine).
            _flush()
            os._exit(exc.code)
        code = 0 if exc.code is None else exc.code
        if isinstance(code, int) and threading.active_count() == 1:
            _flush()
            atexit._run_exitfuncs()  # what an ordinary exit runs first (coverage, tempfile)
            _flush()
            os._exit(code)
        raise


def _flush() -> None:
    """stdout and stderr written out; a reader that has gone away (`| head`) is ignored."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed pipe; a closed stream
            stream.flush()
