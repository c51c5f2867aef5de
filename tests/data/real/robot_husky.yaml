# Clearpath Husky A200 (BorealTC data set, MIT): physical constants and column mapping only.
# Constants from BorealTC utils/constants.py (HuskyConstants): K_t 0.044 N m/A, gear 78.71,
# no-load current 1.35 A, mass 70 kg; wheel radius 0.165 m (Husky A200 wheel).
name: husky-borealtc
robot:
  inertia_kgm2: 1.2e-4           # motor side, guess (rotor + reflected wheels)
  viscous_nms_per_rad: 0.0
  coulomb_nm: 0.0                # the no-load current below stands for it
  wheel_radius_m: 0.165
  gear_ratio: 78.71
  mass_kg: 70.0
  driving_resistance_n: 30.0     # guess (~4 % of weight)
log:
  time: time
  torque_left: curL              # one motor per side, driving both wheels of that side
  torque_right: curR
  torque_input: current_unsigned # never negative, even while reversing
  torque_constant_nm_per_a: 0.044
  no_load_current_a: 1.35
  encoder_left: velL
  encoder_right: velR
  encoder_input: velocity_mps
