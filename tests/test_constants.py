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


# --- kalman / smoothed: where the noise levels are fitted, the filter's macro step --------


def _fuse_spied(monkeypatch, seconds: float, vo_rate_hz: float, dt_s: float = 0.01):
    """Run `fuse` on a constant-speed log with the level fit replaced by a spy; returns the
    tuning stretch's last sample time and the full run's segment boundaries (samples)."""
    from slipcli.estimation import fusion
    from slipcli.estimation.kalman import Model
    from slipcli.robot import NoiseSettings

    seen = {}

    def spy_fit(seg, model, start, free):
        seen["tune_end_s"] = seg.bounds[-1] * dt_s
        return start, 0.0

    real_forward = fusion.forward

    def spy_forward(seg, model, levels):
        seen["bounds"] = seg.bounds.copy()
        return real_forward(seg, model, levels)

    monkeypatch.setattr(fusion, "fit_levels", spy_fit)
    monkeypatch.setattr(fusion, "forward", spy_forward)
    n = int(round(seconds / dt_s)) + 1
    t = np.arange(n) * dt_s
    speed = np.full(n, 0.3)
    vo_t = np.arange(0.0, seconds, 1.0 / vo_rate_hz) + 0.5 * dt_s
    model = Model(30.6, 0.0, 0.3, 16.0, 0.01, 3.0, 0.01, 0.01)
    fusion.fuse(t, dt_s, 0, np.full(n, 16.0), speed, np.zeros(n, dtype=bool), model,
                vo_t, 0.3 * vo_t, None, NoiseSettings(), smoothed=False)  # fmt: skip
    return seen


def test_noise_levels_are_fitted_on_the_first_120_s_or_300_poses(monkeypatch):
    """kalman.py: the levels are fitted on the log's start up to its 300th VO pose, on at
    least 120 s (or the whole log), then the whole log is filtered with them."""
    fast_vo = _fuse_spied(monkeypatch, 200.0, 10.0)  # 300th pose at 30 s: 120 s
    assert fast_vo["tune_end_s"] == pytest.approx(120.0, abs=0.011)
    slow_vo = _fuse_spied(monkeypatch, 400.0, 1.0)  # 300th pose at 300 s
    assert slow_vo["tune_end_s"] == pytest.approx(300.0, abs=0.011)
    short = _fuse_spied(monkeypatch, 60.0, 10.0)  # shorter than 120 s: all of it
    assert short["tune_end_s"] == pytest.approx(60.0, abs=0.011)


def test_the_filter_steps_in_10_ms_segments_cut_at_each_pose(monkeypatch):
    seen = _fuse_spied(monkeypatch, 5.0, 2.0, dt_s=1e-3)
    poses = {1 + 500 * j for j in range(10)}  # the first sample after each pose
    assert set(seen["bounds"].tolist()) == set(range(0, 5001, 10)) | poses  # 10 ms at 1 kHz
