"""Names of the simulator's scenarios and terrains (plain Python: the CLI lists them
without loading numpy). scenarios.py and plant.py define what each name is."""

from __future__ import annotations

PLANAR_SCENARIOS = ("figure8", "square", "skid_turns")  # with turns: sim/planar.py
SCENARIOS = ("paper", "stop_and_go", "long", *PLANAR_SCENARIOS)
TERRAINS = ("alumina", "concrete")
