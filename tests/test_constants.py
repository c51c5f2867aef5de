"""Shared estimator constants, each held by a behaviour it decides (issue 18: a mutation of
any of them fails a test; bench/mutants.py lists them and which test catches each).

The other constants are held elsewhere: MIN_UPDATE_STEPS, START_FORCE_SHARE,
FDR_GAIN_INTERVAL_S and the still threshold in test_sre_rest.py, the creep band in
test_creep.py. The tests here read no constant from the module they check: the values
they expect are written out, so a changed constant shows as a failure.
"""

from __future__ import annotations

import numpy as np
import pytest

from slipcli.estimation.dfo import encoder_quantum_rad


def test_a_fine_encoder_is_an_encoder_and_float_rounding_is_not():
    """The quantum floor lies between logged-float rounding (0.2 urad here) and the finest
    encoder slipcli takes as one (1.5 urad: 22 bits a motor turn): steps below 1 urad are
    rounding, steps above it counts."""
    counts = np.floor(np.linspace(0.0, 3e-3, 5000) / 1.5e-6)  # 0 or 1 count a step
    fine = counts * 1.5e-6
    assert encoder_quantum_rad((fine,), 0.0) == pytest.approx(1.5e-6, rel=1e-9)
    coarse = np.floor(np.linspace(0.0, 0.05, 5000) / 1e-4) * 1e-4
    rounding = 2e-7 * (np.arange(coarse.size) % 2)  # a logger's float rounding
    assert encoder_quantum_rad((coarse + rounding,), 0.0) == pytest.approx(1e-4, rel=1e-2)
