"""One library function per command: read -> align -> estimate -> metrics -> report files.

The CLI calls these and prints; they compute, and raise SlipError for what a user can fix.
One module per runner: `estimate.py`, `simulate.py`, `tune.py`; `common.py` what they share.
"""

from __future__ import annotations

from slipcli.pipeline.common import Progress, default_out_dir, input_sha256, provenance
from slipcli.pipeline.estimate import (
    TRAJECTORY_FORMATS,
    EstimateRun,
    run_estimate,
    trajectory_columns,
)
from slipcli.pipeline.simulate import SIM_RANGES, SimulateOptions, run_simulate, simulate_columns
from slipcli.pipeline.tune import TuneRun, run_tune

__all__ = [
    "SIM_RANGES",
    "TRAJECTORY_FORMATS",
    "EstimateRun",
    "Progress",
    "SimulateOptions",
    "TuneRun",
    "default_out_dir",
    "input_sha256",
    "provenance",
    "run_estimate",
    "run_simulate",
    "run_tune",
    "simulate_columns",
    "trajectory_columns",
]
