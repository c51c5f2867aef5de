# slipcli robot file (all keys shown; defaults are the paper's Table I robot).
# Angles, torques and inertia are motor side unless a *_side key says otherwise.
name: sample-logs (the paper's robot, Table I)
robot:
  inertia_kgm2: 4.8e-06  # J, inertia seen from the motor side [kg m^2]; range 1e-09 .. 100
  viscous_nms_per_rad: 6.3e-05  # B, viscous friction, motor side [N m s/rad]; range 0 .. 100
  coulomb_nm: 0.023  # T_fr, Coulomb friction, motor side [N m]; range 0 .. 10000
  wheel_radius_m: 0.05  # r, wheel radius [m]; range 0.001 .. 5
  gear_ratio: 31.0  # G, motor turns per wheel turn [-]; range 0.01 .. 10000
  mass_kg: 30.6  # M, robot mass [kg]; range 0.01 .. 100000
  driving_resistance_n: 16.0  # F_dr, mean driving resistance [N]; range 0 .. 1e+06
  driving_resistance_speed_ns_per_m: 0.0  # b in F_dr + b |V|, speed-dependent resistance (0: constant, as the paper) [N s/m]; range 0 .. 100000
  track_width_m: 0.4  # W, distance between the left and right wheels [m]; range 0.01 .. 100
  track_width_factor: 1.0  # chi, effective track width over W (ICR factor; 1: differential drive, > 1: skid-steer) [-]; range 0.5 .. 10
  turning_resistance_ns_per_rad: 0.0  # c in F_dr + c |yaw rate|, turning resistance (skid-steer) [N s/rad]; range 0 .. 100000
  coulomb_creep_rad_s: 1.5  # motor speed below which T_fr is not fully developed; the observer takes the smallest friction consistent with the data there (0: full T_fr) [rad/s]; range 0 .. 10000
  torque_scale: 1.0  # gain on the logged torque, after any current -> torque conversion (tune-fdr --torque-scale fits it) [-]; range 0.001 .. 1000
estimator:
  sample_time_s: 0.001  # T_2, the estimator's uniform time step [s]; auto: filter_tau_s / 10; range 1e-05 .. 1
  filter_tau_s: 0.01  # tau of the observer's first-order filters [s]; auto: the larger of 10 ms and 3 log sample periods (median); range 0.0001 .. 10
  epsilon_mps: 0.01  # epsilon of eq. (4), the smallest denominator [m/s]; range 1e-06 .. 1
  start: auto  # auto: from rest if the log starts at rest, else moving with no slip; rest; moving; wheel_speed: start once V_w reaches start_wheel_speed_mps
  start_wheel_speed_mps: 0.15  # wheel speed that starts the estimator [m/s]; range 0.0001 .. 10
  gamma_1: 0.5  # share of the VO error put on velocity, eq. (18) [-]; range 0 .. 1
  gamma_2: 0.5  # share of the VO error put on F_dr, eq. (19) [-]; range 0 .. 1
  max_gap_s: 0.1  # longest gap between log samples bridged by interpolation [s]; auto: the larger of 0.1 s and 5 log sample periods (median); range 0.0001 .. 3600
log:
  time: t  # time column
  time_unit: s  # unit of the time column
  torque_left: torque_l  # left torque (or current) column, or a list of columns (summed: one per motor)
  torque_right: torque_r  # right torque (or current) column(s)
  torque_side: motor  # torque given at the motor or at the wheel
  torque_input: torque  # torque [N m]; current [A] times torque_constant_nm_per_a; current_unsigned: |current| [A] signed by the wheel's direction; power: current [A] times the voltage column [V] times efficiency over the motor speed
  torque_constant_nm_per_a: 0.0  # motor torque constant, for current input [N m/A]; range 0 .. 100
  encoder_left: enc_l  # left encoder column, or a list of columns (averaged: one per wheel)
  encoder_right: enc_r  # right encoder column(s)
  encoder_side: motor  # encoder at the motor or at the wheel
  encoder_input: angle_rad  # cumulative angle [rad], counts (with counts_per_rev), angular velocity [rad/s], or wheel surface speed [m/s] (velocity_mps: wheel side by definition)
  counts_per_rev: 0.0  # encoder counts per revolution, for counts input; range 0 .. 1e+09
  vo_x: vo_x  # visual odometry x column [m] (empty on rows without a pose)
  vo_y: vo_y  # visual odometry y column [m]
  vo_yaw: vo_yaw  # visual odometry yaw column [rad]
  truth_x: gt_x  # ground-truth position column [m] (optional)
  truth_v: gt_v  # ground-truth velocity column [m/s] (optional)
  drive: sides  # sides: a motor (or motors) per side, columns per side; single: one motor drives all wheels (motor_torque, motor_encoder; plant values per half of it)
  motor_torque: torque  # the one motor's torque (or current) column, drive: single
  motor_encoder: enc  # the one motor's encoder column, drive: single
  no_load_current_a: 0.0  # no-load current, taken off the current against the motion [A] (current inputs; the same as coulomb_nm = K_t I_0: use one of the two); range 0 .. 10000
  voltage: ''  # supply voltage column [V], for torque_input: power
  efficiency: 1.0  # motor + drive efficiency, for torque_input: power [-]; range 0.01 .. 1
  imu_accel_x: imu_ax  # IMU forward acceleration column [m/s^2] (optional)
  imu_gyro_z: imu_wz  # IMU yaw rate column [rad/s] (optional)
mcap:
  joint_topic: /joint_states  # JointState topic with the wheel encoders (and effort = torque)
  left_joint: left_wheel_joint  # joint name of the left driven wheel, or a list of them (four-wheel skid-steer: [front_left, rear_left]; efforts summed, positions averaged)
  right_joint: right_wheel_joint  # joint name(s) of the right driven wheel(s)
  joint_side: wheel  # JointState position/effort at the wheel (ROS convention) or at the motor
  torque_topic: ''  # optional commanded torque topic, Float64MultiArray [left, right]; empty: JointState effort
  torque_side: wheel  # torque_topic values at the wheel or motor
  vo_topic: /vo/odom  # VO topic: Odometry, PoseStamped or PoseWithCovarianceStamped
  truth_topic: /ground_truth/odom  # optional truth topic: Odometry, or JointState of an undriven wheel
  truth_joint: ''  # joint name of the undriven truth wheel (JointState truth)
  truth_wheel_radius_m: 0.0  # radius of the undriven truth wheel [m]; range 0 .. 5
  time_source: header  # header: message header.stamp (default); log: the recorder's log time
  imu_topic: /imu/data  # optional sensor_msgs/Imu topic: linear_acceleration.x (forward) and angular_velocity.z (yaw rate); the default is read if present; empty: none
noise:
  vo_std_m: auto  # VO position noise, 1-sigma [m]; auto: the VO message covariance, else from the log (the scatter of VO minus wheel odometry); range 1e-06 .. 100
  vo_delay_s: auto  # kalman: VO's stamps behind the wheels' clock (its latency) [s]; auto: from the log where it shows (VO against wheel odometry), else 0; range -1 .. 1
  accel_mps2_per_rthz: auto  # kalman: white acceleration density, the force model's error [m/s^2/sqrt(Hz)]; range 1e-06 .. 100
  fdr_walk_n_per_rts: auto  # kalman: random-walk density of F_dr [N/sqrt(s)]; range 1e-06 .. 10000
  wheel_speed_std_mps: auto  # kalman: wheel-speed measurement noise at no slip, 1-sigma [m/s]; range 1e-06 .. 10
  slip_gain: auto  # kalman: wheel-speed std grows by slip_gain * |V_w - V_hat| [-]; range 0 .. 100
  zupt_std_mps: auto  # kalman: zero-velocity update at rest, 1-sigma [m/s]; auto: 1 mm/s; range 1e-06 .. 1
  baseline_accel_mps2_per_rthz: auto  # wheel_kf/wheel_rts: white acceleration density [m/s^2/sqrt(Hz)]; range 1e-06 .. 100
  baseline_wheel_speed_std_mps: auto  # wheel_kf/wheel_rts: wheel-speed measurement noise, 1-sigma [m/s]; range 1e-06 .. 10
  slip_walk_per_rts: auto  # kalman: random-walk density of the slip ratio (V_w - V) / V_w [1/sqrt(s)]; range 1e-07 .. 1
  imu_accel_mps2_per_rthz: auto  # kalman: noise density of the IMU's forward acceleration, used only where the log has one [m/s^2/sqrt(Hz)]; auto: from its scatter at rest, fitted per log; range 1e-06 .. 100
heading:
  wheel_yaw_rate_noise_rad_per_sqrt_s: auto  # wheel yaw rate noise density, floor [rad/sqrt(s)]; auto: fitted per log; range 1e-06 .. 10
  wheel_yaw_rate_error_ratio: auto  # wheel yaw rate error per unit of yaw rate (slip, ICR) [-]; auto: fitted per log; range 0 .. 10
  gyro_noise_rad_per_sqrt_s: auto  # gyro angle random walk [rad/sqrt(s)]; auto: fitted per log; range 1e-07 .. 10
  gyro_bias_walk_rad_s_per_sqrt_s: 0.0001  # gyro bias random walk [rad/s/sqrt(s)]; range 1e-08 .. 10
  vo_yaw_noise_rad: auto  # 1-sigma noise of a VO pose's yaw [rad]; auto: fitted per log; range 1e-06 .. 3.2
  vo_position_noise_m: 0.005  # 1-sigma noise of a VO pose's x and y [m]; range 1e-06 .. 100
  drift_ratio: 0.02  # 2-D dead-reckoning drift per metre travelled [m/m]; range 1e-06 .. 10
  wheel_yaw_scale_walk_per_sqrt_s: auto  # random walk of the wheels' yaw-rate scale error (slip, ICR) [1/sqrt(s)]; auto: fitted per log; range 1e-08 .. 10
