"""ROS 2 message definitions (ros2msg text, dependencies appended) for simulated MCAP logs."""

_SEP = "=" * 80
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id"
_VECTOR = "float64 x\nfloat64 y\nfloat64 z"


def _join(*parts: str) -> str:
    return f"\n{_SEP}\n".join(parts) + "\n"


JOINT_STATE = _join(
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
    "float64[] effort",
    _HEADER,
    _TIME,
)

ODOMETRY = _join(
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist",
    _HEADER,
    _TIME,
    "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance",
    "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    f"MSG: geometry_msgs/Point\n{_VECTOR}",
    f"MSG: geometry_msgs/Quaternion\n{_VECTOR}\nfloat64 w",
    "MSG: geometry_msgs/TwistWithCovariance\ngeometry_msgs/Twist twist\nfloat64[36] covariance",
    "MSG: geometry_msgs/Twist\ngeometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    f"MSG: geometry_msgs/Vector3\n{_VECTOR}",
)

IMU = _join(
    "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance",
    _HEADER,
    _TIME,
    f"MSG: geometry_msgs/Quaternion\n{_VECTOR}\nfloat64 w",
    f"MSG: geometry_msgs/Vector3\n{_VECTOR}",
)
