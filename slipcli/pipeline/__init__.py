"""One library function per command: read -> align -> estimate -> metrics -> report files.

The CLI calls these and prints; they compute, and raise SlipError for what a user can fix.
One module per runner: `estimate.py`, `simulate.py`, `tune.py`; `common.py` what they share.
"""

from __future__ import annotations

import importlib
from typing import Any

from slipcli.pipeline.common import Progress, default_out_dir, input_sha256, provenance
from slipcli.pipeline.estimate import (
    TRAJECTORY_FORMATS,
    EstimateRun,
    run_estimate,
    trajectory_columns,
)

# simulate and tune load on first use (PEP 562): `slipcli estimate` does not need the
# simulator's modules (about 20 ms of its start-up)
_LAZY = {
    "SIM_RANGES": "simulate",
    "SimulateOptions": "simulate",
    "run_simulate": "simulate",
    "simulate_columns": "simulate",
    "TuneRun": "tune",
    "run_tune": "tune",
}


def __getattr__(name: str) -> Any:
    """The simulate and tune runners' names, imported when first asked for."""
    if name in _LAZY:
        return getattr(importlib.import_module(f"slipcli.pipeline.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
