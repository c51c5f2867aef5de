# FrictionMaps DS5 F1/10 car (MIT): one VESC-driven motor, four-wheel drive through
# differentials (drive: single). Constants as in robot_ds5.yaml (wheel side, gear_ratio 1);
# the inertia is per half of the drive train (slipcli splits the one motor over two sides).
name: f1tenth-ds5-single
robot:
  inertia_kgm2: 3.1e-3
  viscous_nms_per_rad: 0.0
  coulomb_nm: 0.0
  wheel_radius_m: 0.0508
  gear_ratio: 1.0
  mass_kg: 3.3325
  driving_resistance_n: 1.2
log:
  time: t_ns
  time_unit: ns
  drive: single
  motor_torque: cM
  motor_encoder: v_mps
  torque_input: current
  torque_constant_nm_per_a: 0.0543
  encoder_input: velocity_mps
