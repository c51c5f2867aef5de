"""The robot file's schema: every section and key with its unit, meaning, check and range.

The single source of keys: `robot.robot_from_mapping` validates against it and
`robot.render_robot` (`slipcli robot show`) renders it. Defaults live on the dataclasses in
`robot.py`; a new key is a field there and a `_Key` here, each at the end of its section.
"""

from __future__ import annotations

from dataclasses import dataclass

from slipcli.choices import (
    DRIVES,
    ENCODER_INPUTS,
    SIDES,
    START_MODES,
    TIME_SOURCES,
    TIME_UNITS,
    TORQUE_INPUTS,
)


@dataclass(frozen=True)
class _Key:
    doc: str
    check: str = ""  # "pos" (> 0), "nonneg" (>= 0), "unit" (0 < v < 1), or "" (none)
    # An "auto_" prefix ("auto_pos") also accepts the text "auto"; "columns": a column name or
    # a list of them.
    choices: tuple[str, ...] = ()
    low: float | None = None  # physical range of a number, both ends included
    high: float | None = None

    def range_text(self) -> str:
        """The physical range as `robot show` prints it, e.g. "0.01 .. 1e+05"."""
        if self.low is None and self.high is None:
            return ""
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        return f"{low} .. {high}"


# Section name in the file -> (dataclass field on Robot, documentation per key).
_SCHEMA: dict[str, tuple[str, dict[str, _Key]]] = {
    "robot": (
        "plant",
        {
            "inertia_kgm2": _Key(
                "J, inertia seen from the motor side [kg m^2]", "pos", low=1e-9, high=100.0
            ),
            "viscous_nms_per_rad": _Key(
                "B, viscous friction, motor side [N m s/rad]", "nonneg", low=0.0, high=100.0
            ),
            "coulomb_nm": _Key(
                "T_fr, Coulomb friction, motor side [N m]", "nonneg", low=0.0, high=1e4
            ),
            "wheel_radius_m": _Key("r, wheel radius [m]", "pos", low=0.001, high=5.0),
            "gear_ratio": _Key("G, motor turns per wheel turn [-]", "pos", low=0.01, high=1e4),
            "mass_kg": _Key("M, robot mass [kg]", "pos", low=0.01, high=1e5),
            "driving_resistance_n": _Key(
                "F_dr, mean driving resistance [N]", "nonneg", low=0.0, high=1e6
            ),
            "driving_resistance_speed_ns_per_m": _Key(
                "b in F_dr + b |V|, speed-dependent resistance (0: constant, as the paper) [N s/m]",
                "nonneg",
                low=0.0,
                high=1e5,
            ),
            "track_width_m": _Key(
                "W, distance between the left and right wheels [m]", "pos", low=0.01, high=100.0
            ),
            "track_width_factor": _Key(
                "chi, effective track width over W (ICR factor; 1: differential drive,"
                " > 1: skid-steer) [-]",
                "pos",
                low=0.5,
                high=10.0,
            ),
            "turning_resistance_ns_per_rad": _Key(
                "c in F_dr + c |yaw rate|, turning resistance (skid-steer) [N s/rad]",
                "nonneg",
                low=0.0,
                high=100000.0,
            ),
            "coulomb_creep_rad_s": _Key(
                "motor speed below which T_fr is not fully developed; the observer takes the"
                " smallest friction consistent with the data there (0: full T_fr) [rad/s]",
                "nonneg",
                low=0.0,
                high=1e4,
            ),
            "torque_scale": _Key(
                "gain on the logged torque, after any current -> torque conversion"
                " (tune-fdr --torque-scale fits it) [-]",
                "pos",
                low=1e-3,
                high=1e3,
            ),
        },
    ),
    "estimator": (
        "estimator",
        {
            "sample_time_s": _Key(
                "T_2, the estimator's uniform time step [s]; auto: filter_tau_s / 10",
                "auto_pos",
                low=1e-5,
                high=1.0,
            ),
            "filter_tau_s": _Key(
                "tau of the observer's first-order filters [s]; auto: the larger of 10 ms and"
                " 3 log sample periods (median)",
                "auto_pos",
                low=1e-4,
                high=10.0,
            ),
            "epsilon_mps": _Key(
                "epsilon of eq. (4), the smallest denominator [m/s]", "pos", low=1e-6, high=1.0
            ),
            "start": _Key(
                "auto: from rest if the log starts at rest, else moving with no slip;"
                " rest; moving; wheel_speed: start once V_w reaches start_wheel_speed_mps",
                choices=START_MODES,
            ),
            "start_wheel_speed_mps": _Key(
                "wheel speed that starts the estimator [m/s]", "pos", low=1e-4, high=10.0
            ),
            "gamma_1": _Key(
                "share of the VO error put on velocity, eq. (18) [-]", "unit", low=0.0, high=1.0
            ),
            "gamma_2": _Key(
                "share of the VO error put on F_dr, eq. (19) [-]", "unit", low=0.0, high=1.0
            ),
            "max_gap_s": _Key(
                "longest gap between log samples bridged by interpolation [s]; auto: the larger"
                " of 0.1 s and 5 log sample periods (median)",
                "auto_pos",
                low=1e-4,
                high=3600.0,
            ),
        },
    ),
    "log": (
        "log",
        {
            "time": _Key("time column"),
            "time_unit": _Key("unit of the time column", choices=TIME_UNITS),
            "torque_left": _Key(
                "left torque (or current) column, or a list of columns (summed: one per motor)",
                "columns",
            ),
            "torque_right": _Key("right torque (or current) column(s)", "columns"),
            "torque_side": _Key("torque given at the motor or at the wheel", choices=SIDES),
            "torque_input": _Key(
                "torque [N m]; current [A] times torque_constant_nm_per_a; current_unsigned:"
                " |current| [A] signed by the wheel's direction; power: current [A] times the"
                " voltage column [V] times efficiency over the motor speed",
                choices=TORQUE_INPUTS,
            ),
            "torque_constant_nm_per_a": _Key(
                "motor torque constant, for current input [N m/A]", "nonneg", low=0.0, high=100.0
            ),
            "encoder_left": _Key(
                "left encoder column, or a list of columns (averaged: one per wheel)", "columns"
            ),
            "encoder_right": _Key("right encoder column(s)", "columns"),
            "encoder_side": _Key("encoder at the motor or at the wheel", choices=SIDES),
            "encoder_input": _Key(
                "cumulative angle [rad], counts (with counts_per_rev), angular velocity [rad/s],"
                " or wheel surface speed [m/s] (velocity_mps: wheel side by definition)",
                choices=ENCODER_INPUTS,
            ),
            "counts_per_rev": _Key(
                "encoder counts per revolution, for counts input",
                "nonneg",
                low=0.0,
                high=1e9,
            ),
            "vo_x": _Key("visual odometry x column [m] (empty on rows without a pose)"),
            "vo_y": _Key("visual odometry y column [m]"),
            "vo_yaw": _Key("visual odometry yaw column [rad]"),
            "truth_x": _Key("ground-truth position column [m] (optional)"),
            "truth_v": _Key("ground-truth velocity column [m/s] (optional)"),
            "drive": _Key(
                "sides: a motor (or motors) per side, columns per side; single: one motor drives"
                " all wheels (motor_torque, motor_encoder; plant values per half of it)",
                choices=DRIVES,
            ),
            "motor_torque": _Key("the one motor's torque (or current) column, drive: single"),
            "motor_encoder": _Key("the one motor's encoder column, drive: single"),
            "no_load_current_a": _Key(
                "no-load current, taken off the current against the motion [A] (current inputs;"
                " the same as coulomb_nm = K_t I_0: use one of the two)",
                "nonneg",
                low=0.0,
                high=1e4,
            ),
            "voltage": _Key("supply voltage column [V], for torque_input: power"),
            "efficiency": _Key(
                "motor + drive efficiency, for torque_input: power [-]", "pos", low=0.01, high=1.0
            ),
            "imu_accel_x": _Key("IMU forward acceleration column [m/s^2] (optional)"),
            "imu_gyro_z": _Key("IMU yaw rate column [rad/s] (optional)"),
        },
    ),
    "mcap": (
        "mcap",
        {
            "joint_topic": _Key("JointState topic with the wheel encoders (and effort = torque)"),
            "left_joint": _Key(
                "joint name of the left driven wheel, or a list of them (four-wheel skid-steer:"
                " [front_left, rear_left]; efforts summed, positions averaged)",
                "columns",
            ),
            "right_joint": _Key("joint name(s) of the right driven wheel(s)", "columns"),
            "joint_side": _Key(
                "JointState position/effort at the wheel (ROS convention) or at the motor",
                choices=SIDES,
            ),
            "torque_topic": _Key(
                "optional commanded torque topic, Float64MultiArray [left, right];"
                " empty: JointState effort"
            ),
            "torque_side": _Key("torque_topic values at the wheel or motor", choices=SIDES),
            "vo_topic": _Key("VO topic: Odometry, PoseStamped or PoseWithCovarianceStamped"),
            "truth_topic": _Key(
                "optional truth topic: Odometry, or JointState of an undriven wheel"
            ),
            "truth_joint": _Key("joint name of the undriven truth wheel (JointState truth)"),
            "truth_wheel_radius_m": _Key(
                "radius of the undriven truth wheel [m]", "nonneg", low=0.0, high=5.0
            ),
            "time_source": _Key(
                "header: message header.stamp (default); log: the recorder's log time",
                choices=TIME_SOURCES,
            ),
            "imu_topic": _Key(
                "optional sensor_msgs/Imu topic: linear_acceleration.x (forward) and"
                " angular_velocity.z (yaw rate); the default is read if present; empty: none"
            ),
        },
    ),
    "noise": (
        "noise",
        {
            "vo_std_m": _Key(
                "VO position noise, 1-sigma [m]; auto: the VO message covariance, else from the log"
                " (the scatter of VO minus wheel odometry)",
                "auto_pos",
                low=1e-06,
                high=100.0,
            ),
            "vo_delay_s": _Key(
                "kalman: VO's stamps behind the wheels' clock (its latency) [s]; auto: from the"
                " log where it shows (VO against wheel odometry), else 0",
                "auto_",
                low=-1.0,
                high=1.0,
            ),
            "accel_mps2_per_rthz": _Key(
                "kalman: white acceleration density, the force model's error [m/s^2/sqrt(Hz)]",
                "auto_pos",
                low=1e-06,
                high=100.0,
            ),
            "fdr_walk_n_per_rts": _Key(
                "kalman: random-walk density of F_dr [N/sqrt(s)]",
                "auto_pos",
                low=1e-06,
                high=10000.0,
            ),
            "wheel_speed_std_mps": _Key(
                "kalman: wheel-speed measurement noise at no slip, 1-sigma [m/s]",
                "auto_pos",
                low=1e-06,
                high=10.0,
            ),
            "slip_gain": _Key(
                "kalman: wheel-speed std grows by slip_gain * |V_w - V_hat| [-]",
                "auto_nonneg",
                low=0.0,
                high=100.0,
            ),
            "zupt_std_mps": _Key(
                "kalman: zero-velocity update at rest, 1-sigma [m/s]; auto: 1 mm/s",
                "auto_pos",
                low=1e-06,
                high=1.0,
            ),
            "baseline_accel_mps2_per_rthz": _Key(
                "wheel_kf/wheel_rts: white acceleration density [m/s^2/sqrt(Hz)]",
                "auto_pos",
                low=1e-06,
                high=100.0,
            ),
            "baseline_wheel_speed_std_mps": _Key(
                "wheel_kf/wheel_rts: wheel-speed measurement noise, 1-sigma [m/s]",
                "auto_pos",
                low=1e-06,
                high=10.0,
            ),
            "slip_walk_per_rts": _Key(
                "kalman: random-walk density of the slip ratio (V_w - V) / V_w [1/sqrt(s)]",
                "auto_pos",
                low=1e-07,
                high=1.0,
            ),
            "imu_accel_mps2_per_rthz": _Key(
                "kalman: noise density of the IMU's forward acceleration, used only where the log"
                " has one [m/s^2/sqrt(Hz)]; auto: from its scatter at rest, fitted per log",
                "auto_pos",
                low=1e-06,
                high=100.0,
            ),
        },
    ),
    "heading": (
        "heading",
        {
            "wheel_yaw_rate_noise_rad_per_sqrt_s": _Key(
                "wheel yaw rate noise density, floor [rad/sqrt(s)]; auto: fitted per log",
                "auto_pos",
                low=1e-06,
                high=10.0,
            ),
            "wheel_yaw_rate_error_ratio": _Key(
                "wheel yaw rate error per unit of yaw rate (slip, ICR) [-]; auto: fitted per log",
                "auto_nonneg",
                low=0.0,
                high=10.0,
            ),
            "gyro_noise_rad_per_sqrt_s": _Key(
                "gyro angle random walk [rad/sqrt(s)]; auto: fitted per log",
                "auto_pos",
                low=1e-07,
                high=10.0,
            ),
            "gyro_bias_walk_rad_s_per_sqrt_s": _Key(
                "gyro bias random walk [rad/s/sqrt(s)]", "pos", low=1e-08, high=10.0
            ),
            "vo_yaw_noise_rad": _Key(
                "1-sigma noise of a VO pose's yaw [rad]; auto: fitted per log",
                "auto_pos",
                low=1e-06,
                high=3.2,
            ),
            "vo_position_noise_m": _Key(
                "1-sigma noise of a VO pose's x and y [m]", "pos", low=1e-06, high=100.0
            ),
            "drift_ratio": _Key(
                "2-D dead-reckoning drift per metre travelled [m/m]", "pos", low=1e-06, high=10.0
            ),
            "wheel_yaw_scale_walk_per_sqrt_s": _Key(
                "random walk of the wheels' yaw-rate scale error (slip, ICR) [1/sqrt(s)];"
                " auto: fitted per log",
                "auto_pos",
                low=1e-08,
                high=10.0,
            ),
        },
    ),
}
_TOP_KEYS = ("name", *_SCHEMA)
