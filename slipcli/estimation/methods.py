"""The estimation methods by name: one enum that the estimator, batch, tune-fdr and the
command line all use (plain Python, so the CLI can list them without loading numba)."""

from __future__ import annotations

import enum


class Method(str, enum.Enum):
    """A and B are the paper's; kalman and smoothed run its model as a Kalman filter / RTS
    smoother with wheel speed and VO."""

    A = "A"
    B = "B"
    KALMAN = "kalman"
    SMOOTHED = "smoothed"


# batch --method values beyond single methods: both = A and B (the paper's), all = every one.
METHOD_SETS: dict[str, tuple[str, ...]] = {
    "both": (Method.A.value, Method.B.value),
    "all": tuple(m.value for m in Method),
}
BATCH_METHODS: tuple[str, ...] = (*(m.value for m in Method), *METHOD_SETS)
