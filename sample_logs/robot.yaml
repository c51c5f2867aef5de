# slipcli robot file (all keys shown; defaults are the paper's Table I robot).
# Angles, torques and inertia are motor side unless a *_side key says otherwise.
name: sample-logs (the paper's robot, Table I)
robot:
  inertia_kgm2: 4.8e-06  # J, inertia seen from the motor side [kg m^2]
  viscous_nms_per_rad: 6.3e-05  # B, viscous friction, motor side [N m s/rad]
  coulomb_nm: 0.023  # T_fr, Coulomb friction, motor side [N m]
  wheel_radius_m: 0.05  # r, wheel radius [m]
  gear_ratio: 31.0  # G, motor turns per wheel turn [-]
  mass_kg: 30.6  # M, robot mass [kg]
  driving_resistance_n: 16.0  # F_dr, mean driving resistance [N]
estimator:
  sample_time_s: 0.001  # T_2, the estimator's uniform time step [s]
  filter_tau_s: 0.01  # tau of the observer's first-order filters [s]
  epsilon_mps: 0.01  # epsilon of eq. (4), the smallest denominator [m/s]
  start: auto  # auto: from rest if the log starts at rest, else moving with no slip; rest; moving; wheel_speed: start once V_w reaches start_wheel_speed_mps
  start_wheel_speed_mps: 0.15  # wheel speed that starts the estimator [m/s]
  gamma_1: 0.5  # share of the VO error put on velocity, eq. (18) [-]
  gamma_2: 0.5  # share of the VO error put on F_dr, eq. (19) [-]
  max_gap_s: 0.1  # longest gap between log samples bridged by interpolation [s]
log:
  time: t  # time column
  time_unit: s  # unit of the time column
  torque_left: torque_l  # left wheel torque (or current) column
  torque_right: torque_r  # right wheel torque (or current) column
  torque_side: motor  # torque given at the motor or at the wheel
  torque_input: torque  # torque [N m], or motor current [A] times torque_constant_nm_per_a
  torque_constant_nm_per_a: 0.0  # motor torque constant, for current input [N m/A]
  encoder_left: enc_l  # left encoder column
  encoder_right: enc_r  # right encoder column
  encoder_side: motor  # encoder at the motor or at the wheel
  encoder_input: angle_rad  # cumulative angle [rad], counts (with counts_per_rev), or angular velocity [rad/s]
  counts_per_rev: 0.0  # encoder counts per revolution, for counts input
  vo_x: vo_x  # visual odometry x column [m] (empty on rows without a pose)
  vo_y: vo_y  # visual odometry y column [m]
  vo_yaw: vo_yaw  # visual odometry yaw column [rad]
  truth_x: gt_x  # ground-truth position column [m] (optional)
  truth_v: gt_v  # ground-truth velocity column [m/s] (optional)
