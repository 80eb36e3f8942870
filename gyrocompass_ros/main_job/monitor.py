"""The main job's monitor node: subscribes to every simulator and alignment topic."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from gyrocompass_ros.contract import (ALIGNMENT_STATUS, CLOCK_TOPIC, DIAGNOSTICS_TOPIC, DRIFT_TOPIC,
                                      GIMBAL_TOPIC, HEADING_DEG_TOPIC, HEADING_TOPIC, SIMULATOR_TOPICS,
                                      TILT_TOPIC, TRUTH_DRIFT_TOPIC, TRUTH_HEADING_TOPIC,
                                      VELOCITY_TOPIC, joint_values, stamp_s)
from gyrocompass_ros.core.rep103 import quaternion_to_heading
from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos

def _imu_heading(msg: Imu) -> float:
    q = msg.orientation
    return float(quaternion_to_heading((q.x, q.y, q.z, q.w)))


@dataclass
class Record:
    """What the monitor keeps of one topic: the received stamps and values by stamp."""
    stamps: list[float] = field(default_factory=list)
    values: dict[float, tuple] = field(default_factory=dict)

    def add(self, t: float, *value) -> None:
        self.stamps.append(t)
        self.values[t] = value


class RunMonitor(Node):
    """Subscribes to every simulator and alignment topic and keeps what arrives.

    ``records`` holds the simulator topics and ``alignment/heading`` by stamp;
    ``diagnostics`` the ``alignment`` status key/values by stamp; ``counts`` how many
    messages arrived on the other alignment topics.
    """

    def __init__(self, context: Context, depth: int):
        super().__init__('run_monitor', context=context)
        self.records = {topic: Record() for topic in (*SIMULATOR_TOPICS, HEADING_TOPIC)}
        self.diagnostics: list[tuple[float, int, dict]] = []
        self.counts = dict.fromkeys((HEADING_DEG_TOPIC, DRIFT_TOPIC), 0)
        qos = sensor_qos(depth)
        latched = heading_qos()
        deep_latched = QoSProfile(depth=depth, reliability=latched.reliability,
                                  durability=latched.durability)
        self.create_subscription(ClockMsg, CLOCK_TOPIC,
                                 lambda m: self.records[CLOCK_TOPIC].add(stamp_s(m.clock)), qos)
        self.create_subscription(Vector3Stamped, TILT_TOPIC,
                                 lambda m: self._store_vector(TILT_TOPIC, m), qos)
        self.create_subscription(JointState, GIMBAL_TOPIC, self._on_gimbal, qos)
        self.create_subscription(Imu, TRUTH_HEADING_TOPIC, self._on_truth, qos)
        self.create_subscription(Vector3Stamped, TRUTH_DRIFT_TOPIC,
                                 lambda m: self._store_vector(TRUTH_DRIFT_TOPIC, m), qos)
        self.create_subscription(Imu, HEADING_TOPIC, self._on_heading, deep_latched)
        self.create_subscription(Float64, HEADING_DEG_TOPIC,
                                 lambda m: self._count(HEADING_DEG_TOPIC), deep_latched)
        self.create_subscription(Vector3Stamped, DRIFT_TOPIC,
                                 lambda m: self._count(DRIFT_TOPIC), qos)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, qos)
        # last, so the simulator (waiting for this one) starts with all topics matched
        self.create_subscription(Vector3Stamped, VELOCITY_TOPIC,
                                 lambda m: self._store_vector(VELOCITY_TOPIC, m), qos)

    def _count(self, topic: str) -> None:
        self.counts[topic] += 1

    def _store_vector(self, topic: str, msg: Vector3Stamped) -> None:
        v = msg.vector
        self.records[topic].add(stamp_s(msg.header.stamp), v.x, v.y, v.z)

    def _on_gimbal(self, msg: JointState) -> None:
        values = joint_values(msg)
        if values is not None:
            self.records[GIMBAL_TOPIC].add(stamp_s(msg.header.stamp), *values)

    def _on_truth(self, msg: Imu) -> None:
        self.records[TRUTH_HEADING_TOPIC].add(stamp_s(msg.header.stamp), _imu_heading(msg))

    def _on_heading(self, msg: Imu) -> None:
        self.records[HEADING_TOPIC].add(stamp_s(msg.header.stamp), _imu_heading(msg),
                                        math.sqrt(msg.orientation_covariance[8]))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == ALIGNMENT_STATUS:
                level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
                self.diagnostics.append((stamp_s(msg.header.stamp), level,
                                         {kv.key: kv.value for kv in status.values}))

    def received(self) -> dict[str, int]:
        """Messages received per topic (simulator and alignment outputs)."""
        out = {topic: len(r.stamps) for topic, r in self.records.items()}
        out.update(self.counts)
        out[DIAGNOSTICS_TOPIC] = len(self.diagnostics)
        return out

    def diagnostics_at(self, t: float) -> dict:
        """The last ``alignment`` status stamped at or before ``t`` (empty if none)."""
        last = {}
        for stamp, _, values in self.diagnostics:
            if stamp > t + 1e-9:
                break
            last = values
        return last
