"""How the excerpts here were cut from the shared real data sets (run from the repo root).

- husky_asphalt.csv: BorealTC Husky, asphalt_pro_01.csv rows 0-399 (61 s at 6.5 Hz), with the
  100 Hz IMU's ax and wz (asphalt_imu_01.csv.gz) at the nearest earlier IMU sample.
- ds5_core.csv: FrictionMaps DS5 coreData.csv rows 0-299 (VESC at ~18 Hz) as a user would map
  it for drive: single: t_ns (integer epoch ns), cM [A], cI [A], VI [V], v_mps = -RPM / 7500
  (the log's own ERPM per m/s), imu_ax [m/s^2] and imu_wz [rad/s] from imuData.csv (g, deg/s).
Licences: LICENSE-BorealTC and LICENSE-FrictionMaps (both MIT) beside them.
"""

import numpy as np
import pandas as pd

SHARED = "/work/shared/real"
OUT = "tests/data/real"

husky = pd.read_csv(f"{SHARED}/borealtc-husky/asphalt_pro_01.csv").iloc[:400]
imu = pd.read_csv(f"{SHARED}/borealtc-husky/asphalt_imu_01.csv.gz")
at = np.clip(np.searchsorted(imu.time.values, husky.time.values, side="right") - 1, 0, None)
husky = husky.assign(imu_ax=imu.ax.values[at], imu_wz=imu.wz.values[at])
husky.to_csv(f"{OUT}/husky_asphalt.csv", index=False, float_format="%.10g")

core = pd.read_csv(f"{SHARED}/frictionmaps-ds5/coreData.csv").iloc[:300]
t_ns = core.s.values.astype(np.int64) * 10**9 + core.ns.values.astype(np.int64)
ds5_imu = pd.read_csv(f"{SHARED}/frictionmaps-ds5/imuData.csv")
imu_ns = ds5_imu.s.values.astype(np.int64) * 10**9 + ds5_imu.ns.values.astype(np.int64)
at = np.clip(np.searchsorted(imu_ns, t_ns, side="right") - 1, 0, None)
ds5 = pd.DataFrame(
    {
        "t_ns": t_ns,
        "cM": core.cM.values,
        "cI": core.cI.values,
        "VI": core.VI.values,
        "v_mps": -core.RPM.values / 7500.0,
        "imu_ax": ds5_imu.ax.values[at] * 9.80665,
        "imu_wz": np.radians(ds5_imu.wz.values[at]),
    }
)
ds5.to_csv(f"{OUT}/ds5_core.csv", index=False, float_format="%.10g")
