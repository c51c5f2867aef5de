"""`slipcli simulate`: a log with known truth from the simulator, as CSV, Parquet or MCAP."""

from __future__ import annotations

import numbers
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slipcli.errors import ConfigError, OutputError
from slipcli.report.files import TABLE_FORMATS, atomic_file, write_table
from slipcli.robot import Plant, Robot
from slipcli.sim.names import SCENARIOS
from slipcli.sim.planar import PlanarScenario, simulate_planar
from slipcli.sim.plant import TERRAINS, SimConfig, simulate
from slipcli.sim.ros2_log import write_log_mcap
from slipcli.sim.scenarios import scenario

MAX_SEED = 2**32 - 1
MIN_VO_RATE_HZ = 1e-3
# option -> (SimulateOptions field, low, high, unit); both ends allowed. The simulator
# runs 4,500-7,500 samples/s, so 3600 s takes 8-13 minutes; VO comes at most once a sample.
SIM_RANGES: dict[str, tuple[str, float, float, str]] = {
    "--fdr": ("fdr_n", 0.0, 1e4, "N"),
    "--fdr-amplitude": ("fdr_amplitude_n", 0.0, 1e4, "N"),
    "--fdr-speed-coeff": ("fdr_speed_coeff_ns_per_m", 0.0, 1e4, "N s/m"),
    "--duration": ("duration_s", 15.0, 3600.0, "s"),
    "--vo-rate": ("vo_rate_hz", 0.0, 1000.0, "Hz"),
    "--vo-noise": ("vo_noise_m", 0.0, 10.0, "m"),
}


@dataclass(frozen=True)
class SimulateOptions:
    scenario: str = "paper"
    seed: int = 0
    terrain: str = "alumina"
    fdr_n: float = 16.0
    fdr_amplitude_n: float = 0.5
    fdr_speed_coeff_ns_per_m: float = 0.0
    duration_s: float | None = None
    vo_rate_hz: float = 1.0
    vo_noise_m: float = 0.003
    vo_dropout: float = 0.0
    imu_rate_hz: float = 0.0  # straight scenarios: forward accelerometer (sim.plant; 0: none)
    imu_noise_mps2: float = 0.0
    imu_bias_mps2: float = 0.0

    def check(self) -> None:
        """Refuse options the simulator cannot honour (named as on the command line).

        Ranges: SIM_RANGES; NaN and infinity fail every range.
        """
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"--scenario '{self.scenario}' is not one of: {', '.join(SCENARIOS)}")
        if self.terrain not in TERRAINS:
            raise ConfigError(f"--terrain '{self.terrain}' is not one of: {', '.join(TERRAINS)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
            raise ConfigError(f"--seed must be a whole number, got {self.seed!r}")
        if not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"--seed must be between 0 and {MAX_SEED}, got {self.seed}")
        for option, (field, low, high, unit) in SIM_RANGES.items():
            value = getattr(self, field)
            if value is None:
                continue
            if not low <= value <= high:
                raise ConfigError(
                    f"{option} must be between {low:g} and {high:g} {unit}, got {value:g}"
                )
        if not 0 <= self.vo_dropout < 1:
            raise ConfigError(f"--vo-dropout must be in [0, 1), got {self.vo_dropout:g}")
        if 0 < self.vo_rate_hz < MIN_VO_RATE_HZ:
            raise ConfigError(
                f"--vo-rate must be 0 (no VO) or at least {MIN_VO_RATE_HZ:g} Hz,"
                f" got {self.vo_rate_hz:g}"
            )
        if self.duration_s is not None and self.scenario != "long":
            raise ConfigError(
                f"--duration applies to --scenario long only ({self.scenario} has a fixed length)"
            )
        if self.fdr_amplitude_n > self.fdr_n:
            raise ConfigError(
                f"--fdr-amplitude {self.fdr_amplitude_n:g} N is larger than --fdr"
                f" {self.fdr_n:g} N, so F_dr would turn negative; lower --fdr-amplitude"
            )


def simulate_columns(
    opts: SimulateOptions,
    plant: Plant | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Simulate the scenario `opts` describes; returns the log's columns (canonical names,
    with truth). `plant`: the robot's plant (None: the paper's).

    `progress(done, total)` is called every few thousand samples.
    """
    sc = scenario(opts.scenario, opts.seed, opts.duration_s)
    cfg = SimConfig(
        plant=plant or Plant(),
        terrain=TERRAINS[opts.terrain],
        speed_ref_mps=sc.speed_ref(),
        duration_s=sc.duration_s,
        fdr_mean_n=opts.fdr_n,
        fdr_amplitude_n=opts.fdr_amplitude_n,
        fdr_speed_coeff_ns_per_m=opts.fdr_speed_coeff_ns_per_m,
        vo_rate_hz=opts.vo_rate_hz,
        vo_noise_m=opts.vo_noise_m,
        vo_dropout=opts.vo_dropout,
        seed=opts.seed,
        imu_rate_hz=opts.imu_rate_hz,
        imu_noise_mps2=opts.imu_noise_mps2,
        imu_bias_mps2=opts.imu_bias_mps2,
    )
    if isinstance(sc, PlanarScenario):
        return simulate_planar(cfg, sc)
    return simulate(cfg, progress)


def run_simulate(
    out_path: str | Path,
    opts: SimulateOptions,
    robot: Robot | None = None,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
    inputs: Sequence[str | Path] = (),
) -> dict[str, np.ndarray]:
    """`slipcli simulate`: write a simulated log with truth (CSV, CSV.gz, Parquet or MCAP) to
    `out_path`, as `opts` describes, replacing an existing file only with `force`.

    `inputs` (the robot file) are never written over; `progress(done, total)` as for
    `simulate_columns`.
    """
    out_path = Path(out_path)
    as_mcap = out_path.name.lower().endswith(".mcap")
    if not as_mcap and not out_path.name.lower().endswith(TABLE_FORMATS):
        raise OutputError(
            f"{out_path}: unknown log type; use one of {', '.join(TABLE_FORMATS)}, .mcap"
        )
    opts.check()
    plant = robot.plant if robot else Plant()
    with atomic_file(out_path, force, [Path(p) for p in inputs]) as tmp:
        cols = simulate_columns(opts, plant, progress)
        if as_mcap:
            write_log_mcap(cols, tmp, plant.gear_ratio)
        else:
            write_table(cols, tmp)
    return cols
