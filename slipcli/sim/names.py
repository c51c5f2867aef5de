"""Names of the simulator's scenarios and terrains (plain Python: the CLI lists them
without loading numpy). scenarios.py and plant.py define what each name is."""

from __future__ import annotations

SCENARIOS = ("paper", "stop_and_go", "long")
TERRAINS = ("alumina", "concrete")
