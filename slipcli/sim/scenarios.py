"""Named driving scenarios for `slipcli simulate`: a wheel-speed reference and a duration."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slipcli.sim.names import PLANAR_SCENARIOS
from slipcli.sim.planar import PlanarScenario, planar_scenario

STEP_S = 1e-3  # a "sudden" change of the reference takes one control period


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    knots: tuple[tuple[float, float], ...]  # (time s, wheel speed m/s), piecewise linear

    def speed_ref(self) -> Callable[[np.ndarray], np.ndarray]:
        """The speed reference [m/s] as a function of time [s]: the knots, linearly interpolated."""
        times = np.array([k[0] for k in self.knots])
        speeds = np.array([k[1] for k in self.knots])
        return lambda t: np.interp(t, times, speeds)


def _paper() -> Scenario:
    knots = (
        (0.0, 0.0),
        (1.0, 0.0),
        (2.0, 0.1),
        (6.0, 0.1),
        (6.0 + STEP_S, 0.3),
        (11.0, 0.3),
        (11.0 + STEP_S, 0.0),
        (14.0, 0.0),
    )
    return Scenario(
        "paper",
        "Sec. V: cruise at 0.1 m/s, sudden step to 0.3 m/s (big slip), brake to 0 (negative slip)",
        14.0,
        knots,
    )


def _stop_and_go() -> Scenario:
    knots = [(0.0, 0.0), (1.0, 0.0)]
    t = 1.0
    for speed in (0.2, 0.15, 0.25, -0.15, 0.2):
        knots += [(t + 0.5, speed), (t + 4.5, speed), (t + 4.5 + STEP_S, 0.0), (t + 6.5, 0.0)]
        t += 6.5
    return Scenario(
        "stop_and_go", "five drive-stop cycles, one of them in reverse", t + 0.5, tuple(knots)
    )


def _long(seed: int, duration_s: float) -> Scenario:
    rng = np.random.default_rng(seed + 1000)
    knots = [(0.0, 0.0), (1.0, 0.0)]
    t = 1.0
    while t < duration_s - 12.0:
        hold = float(rng.uniform(4.0, 12.0))
        new = float(rng.choice([0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]))
        ramp = STEP_S if rng.random() < 0.3 else float(rng.uniform(0.5, 2.0))
        knots += [(t + ramp, new), (t + ramp + hold, new)]
        t = t + ramp + hold
    knots += [(t + 1.0, 0.0), (duration_s, 0.0)]
    return Scenario("long", "random cruise speeds, steps and stops", duration_s, tuple(knots))


def scenario(
    name: str, seed: int = 0, duration_s: float | None = None
) -> Scenario | PlanarScenario:
    """The scenario called `name`; `duration_s` applies to `long` (default 300 s), `seed` to
    the random profiles.
    """
    if name == "paper":
        return _paper()
    if name == "stop_and_go":
        return _stop_and_go()
    if name == "long":
        return _long(seed, 300.0 if duration_s is None else duration_s)
    if name in PLANAR_SCENARIOS:
        return planar_scenario(name, seed)
    raise ValueError(name)
