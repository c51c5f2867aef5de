"""Shared fixtures: simulated runs with known truth, made once per test session."""

from __future__ import annotations

import functools
from pathlib import Path

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

from slipcli.data import Aligned  # noqa: E402
from slipcli.logs.align import align  # noqa: E402
from slipcli.logs.convert import log_from_columns  # noqa: E402
from slipcli.pipeline import SimulateOptions, simulate_columns  # noqa: E402
from slipcli.robot import Robot, with_overrides  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_LOGS = ROOT / "sample_logs"


@functools.cache
def _simulated(opts: SimulateOptions) -> dict[str, np.ndarray]:
    return simulate_columns(opts)


def simulated(**kwargs) -> dict[str, np.ndarray]:
    """Columns of a simulated log (cached; copy before changing)."""
    return {k: v.copy() for k, v in _simulated(SimulateOptions(**kwargs)).items()}


def aligned_from(columns: dict[str, np.ndarray], robot: Robot | None = None) -> Aligned:
    robot = robot or Robot()
    return align(log_from_columns("sim", robot, columns), robot)


def robot_with_fdr(fdr_n: float) -> Robot:
    return with_overrides(Robot(), driving_resistance_n=fdr_n)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import matplotlib.pyplot as plt

    plt.close("all")
