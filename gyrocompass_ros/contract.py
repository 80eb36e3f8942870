"""The wire contract of the node suite (DESIGN.md §4), in one place and without rclpy.

Everything two programs must agree on to talk to each other: topic and service names,
the diagnostic status name, frames, the gimbal joint, the history depth of the sensor
topics, and the conversions of what is on the wire (header stamps, the gimbal's
``sensor_msgs/JointState``).  The simulator, the alignment node, the recorder and player,
bag replay and the main job all take these from here.

This module imports nothing of the project and nothing of ROS: ``core``, ``bag`` and
``analysis`` may use it.  The QoS profiles need rclpy and live in
:mod:`gyrocompass_ros.nodes.qos`.

Topic names are relative (a namespace applies) except ``/clock`` and ``/diagnostics``.
"""
from __future__ import annotations

from typing import Sequence

# ---------------------------------------------------------------------- topics
CLOCK_TOPIC = '/clock'
TILT_TOPIC = 'platform/tilt'                          # geometry_msgs/Vector3Stamped [rad]
VELOCITY_TOPIC = 'platform/integrator_velocity'       # geometry_msgs/Vector3Stamped [m/s]
GIMBAL_TOPIC = 'platform/gimbal'                      # sensor_msgs/JointState, joint GIMBAL_JOINT
TRUTH_HEADING_TOPIC = 'sim/truth/heading'             # sensor_msgs/Imu (REP-103)
TRUTH_DRIFT_TOPIC = 'sim/truth/gyro_drift'            # geometry_msgs/Vector3Stamped [rad/s]
HEADING_TOPIC = 'alignment/heading'                   # sensor_msgs/Imu (REP-103, covariance)
HEADING_DEG_TOPIC = 'alignment/heading_deg'           # std_msgs/Float64 [deg from north]
DRIFT_TOPIC = 'alignment/gyro_drift'                  # geometry_msgs/Vector3Stamped [rad/s]
DIAGNOSTICS_TOPIC = '/diagnostics'                    # diagnostic_msgs/DiagnosticArray

IMU_TOPIC = 'imu/data_raw'                            # sensor_msgs/Imu (REP-145) of a strapdown IMU

SENSOR_TOPICS = (TILT_TOPIC, VELOCITY_TOPIC, GIMBAL_TOPIC)
"""What the alignment node subscribes to."""
SIMULATOR_TOPICS = (CLOCK_TOPIC, *SENSOR_TOPICS, TRUTH_HEADING_TOPIC, TRUTH_DRIFT_TOPIC)
"""What the platform simulator publishes, ``/clock`` first."""
ALIGNMENT_TOPICS = (HEADING_TOPIC, HEADING_DEG_TOPIC, DRIFT_TOPIC, DIAGNOSTICS_TOPIC)
"""What the alignment node publishes."""
CONTRACT_TOPICS = (*SIMULATOR_TOPICS, *ALIGNMENT_TOPICS)
"""Every topic of the contract (what the recorder records by default)."""
IMU_SIMULATOR_TOPICS = (CLOCK_TOPIC, IMU_TOPIC, TRUTH_HEADING_TOPIC)
"""What the IMU simulator publishes, ``/clock`` first."""
STRAPDOWN_TOPICS = (*IMU_SIMULATOR_TOPICS, *ALIGNMENT_TOPICS)
"""The strapdown pipeline's topics (what its launch has the recorder record)."""

# ---------------------------------------------------------------------- services
INDEX_SERVICE = 'platform/index'          # std_srvs/Trigger: start a 180 deg turn
RESET_SERVICE = 'sim/reset'               # std_srvs/Trigger: restart the simulation at t = 0
RESTART_SERVICE = 'alignment/restart'     # std_srvs/Trigger: start the alignment again
TURNTABLE_SERVICE = 'turntable/rotate'    # std_srvs/Trigger: rotate the IMU about the vertical

ALIGNMENT_STATUS = 'alignment'
"""Name of the alignment node's ``diagnostic_msgs/DiagnosticStatus``."""

# ---------------------------------------------------------------------- frames, joint
PLATFORM_FRAME = 'platform'     # frame_id of tilt, velocity and drift: the platform's axes
VEHICLE_FRAME = 'base_link'     # frame_id of the headings: the vehicle
IMU_FRAME = 'imu_link'          # frame_id of a strapdown IMU's readings (REP-145)
GIMBAL_JOINT = 'azimuth'        # the angle sensor (platform against vehicle) in platform/gimbal

QOS_DEPTH = 2000                # > 1800 steps: a 15-min paper run fits in the history
IMU_QOS_DEPTH = 20000           # IMU messages: 2 s of wall time at 200 Hz and 50x


# ---------------------------------------------------------------------- conversions
def stamp_ns(stamp) -> int:
    """A ``builtin_interfaces/Time`` in integer nanoseconds (exact, for matching)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def stamp_s(stamp) -> float:
    """A ``builtin_interfaces/Time`` in seconds (``sec + nanosec 1e-9``; for display and
    for tables keyed by stamp, not for matching)."""
    return stamp.sec + stamp.nanosec * 1e-9


def gimbal_values(names: Sequence[str], position: Sequence[float], velocity: Sequence[float],
                  joint: str = GIMBAL_JOINT):
    """``(angle, rate)`` of ``joint`` in a JointState's arrays, or None if it has none.

    A message without names carries its only joint.
    """
    names = list(names)
    if names and joint not in names:
        return None
    i = names.index(joint) if names else 0
    if i >= len(position) or i >= len(velocity):
        return None
    return float(position[i]), float(velocity[i])


def joint_values(msg, joint: str = GIMBAL_JOINT):
    """``(angle, rate)`` of ``joint`` in a ``sensor_msgs/JointState`` (any object with
    ``name``, ``position`` and ``velocity``), or None if it has none
    (:func:`gimbal_values`)."""
    return gimbal_values(msg.name, msg.position, msg.velocity, joint)
