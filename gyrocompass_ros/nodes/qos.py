"""The QoS profiles of the contract (:mod:`gyrocompass_ros.contract`); they need rclpy."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gyrocompass_ros.contract import QOS_DEPTH


def sensor_qos(depth: int = QOS_DEPTH) -> QoSProfile:
    """The QoS of the simulator's topics (reliable, keep last ``depth``); use it to subscribe."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)


def heading_qos() -> QoSProfile:
    """QoS of the heading topics: reliable, TRANSIENT_LOCAL, depth 1 (the latest estimate)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
