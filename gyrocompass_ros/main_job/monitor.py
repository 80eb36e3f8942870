"""What the main job's run received of every simulator and alignment topic.

One observer per run receives every contract topic over DDS and keeps each message
serialized, as it arrived; the messages are decoded when the report first reads them,
after the run (:class:`Observed`).  The observer is the recorder when the run is
recorded (:class:`RecordedRun`: its bag is what arrived), otherwise the
:class:`RunMonitor` node.  A second subscriber to every topic beside the recorder only
cost the run its pace: each message a subscription takes is one rclpy callback, and the
run's pace is the callbacks per sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from gyrocompass_ros.bag import BagReader
from gyrocompass_ros.contract import (ALIGNMENT_STATUS, CLOCK_TOPIC, DIAGNOSTICS_TOPIC, DRIFT_TOPIC,
                                      GIMBAL_TOPIC, HEADING_DEG_TOPIC, HEADING_TOPIC, SIMULATOR_TOPICS,
                                      TILT_TOPIC, TRUTH_DRIFT_TOPIC, TRUTH_HEADING_TOPIC,
                                      VELOCITY_TOPIC, joint_values, stamp_s)
from gyrocompass_ros.core.rep103 import quaternion_to_heading
from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos

# every topic observed and its type; velocity last: a simulator waiting for the monitor
# starts once it subscribed (and with it every other topic)
TOPIC_TYPES = {CLOCK_TOPIC: ClockMsg, TILT_TOPIC: Vector3Stamped, GIMBAL_TOPIC: JointState,
               TRUTH_HEADING_TOPIC: Imu, TRUTH_DRIFT_TOPIC: Vector3Stamped, HEADING_TOPIC: Imu,
               HEADING_DEG_TOPIC: Float64, DRIFT_TOPIC: Vector3Stamped,
               DIAGNOSTICS_TOPIC: DiagnosticArray, VELOCITY_TOPIC: Vector3Stamped}
COUNTED = (HEADING_DEG_TOPIC, DRIFT_TOPIC)     # only counted, never decoded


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


class Observed:
    """The serialized messages received per topic, decoded on reading.

    ``records`` holds the simulator topics and ``alignment/heading`` by stamp;
    ``diagnostics`` the ``alignment`` status key/values by stamp; ``counts`` how many
    messages arrived on the other alignment topics.
    """

    def __init__(self):
        self.raw: dict[str, list[bytes]] = {topic: [] for topic in TOPIC_TYPES}
        self._decoded = dict.fromkeys(TOPIC_TYPES, 0)
        self._records = {topic: Record() for topic in (*SIMULATOR_TOPICS, HEADING_TOPIC)}
        self._diagnostics: list[tuple[float, int, dict]] = []

    @property
    def records(self) -> dict[str, Record]:
        self._decode()
        return self._records

    @property
    def diagnostics(self) -> list[tuple[float, int, dict]]:
        self._decode()
        return self._diagnostics

    @property
    def counts(self) -> dict[str, int]:
        return {topic: len(self.raw[topic]) for topic in COUNTED}

    def received(self) -> dict[str, int]:
        """Messages received per topic (simulator and alignment outputs)."""
        return {topic: len(kept) for topic, kept in self.raw.items()}

    def diagnostics_at(self, t: float) -> dict:
        """The last ``alignment`` status stamped at or before ``t`` (empty if none)."""
        last = {}
        for stamp, _, values in self.diagnostics:
            if stamp > t + 1e-9:
                break
            last = values
        return last

    def _decode(self) -> None:
        """Decode what arrived since the last look."""
        for topic, kept in self.raw.items():
            n = self._decoded[topic]
            if topic in COUNTED or n == len(kept):
                continue
            self._decoded[topic] = len(kept)
            msg_type = TOPIC_TYPES[topic]
            for data in kept[n:]:
                self._store(topic, deserialize_message(data, msg_type))

    def _store(self, topic: str, msg) -> None:
        records = self._records
        if topic == CLOCK_TOPIC:
            records[topic].add(stamp_s(msg.clock))
        elif topic == GIMBAL_TOPIC:
            values = joint_values(msg)
            if values is not None:
                records[topic].add(stamp_s(msg.header.stamp), *values)
        elif topic == TRUTH_HEADING_TOPIC:
            records[topic].add(stamp_s(msg.header.stamp), _imu_heading(msg))
        elif topic == HEADING_TOPIC:
            records[topic].add(stamp_s(msg.header.stamp), _imu_heading(msg),
                               math.sqrt(msg.orientation_covariance[8]))
        elif topic == DIAGNOSTICS_TOPIC:
            for status in msg.status:
                if status.name == ALIGNMENT_STATUS:
                    level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
                    self._diagnostics.append((stamp_s(msg.header.stamp), level,
                                              {kv.key: kv.value for kv in status.values}))
        else:
            v = msg.vector
            records[topic].add(stamp_s(msg.header.stamp), v.x, v.y, v.z)


class RunMonitor(Node, Observed):
    """A node that subscribes to every simulator and alignment topic and keeps what arrives.

    The subscriptions are raw: a callback keeps the serialized message and nothing
    else (decoding ten messages per sample in the callbacks cost the run a tenth of its
    pace).
    """

    def __init__(self, context: Context, depth: int):
        Node.__init__(self, 'run_monitor', context=context)
        Observed.__init__(self)
        qos = sensor_qos(depth)
        latched = heading_qos()
        deep_latched = QoSProfile(depth=depth, reliability=latched.reliability,
                                  durability=latched.durability)
        for topic, msg_type in TOPIC_TYPES.items():
            profile = deep_latched if topic in (HEADING_TOPIC, HEADING_DEG_TOPIC) else qos
            self.create_subscription(msg_type, topic, self.raw[topic].append, profile, raw=True)


class RecordedRun(Observed):
    """A recorded run's observer: the recorder.

    While the run goes, :meth:`received` counts what the recorder wrote; once the
    recorder is closed, :meth:`load` reads its bag, and the records are the bag's.
    """

    def __init__(self, recorder):
        super().__init__()
        self.recorder = recorder
        self._names = {recorder.resolve_topic_name(topic): topic for topic in TOPIC_TYPES}
        self.loaded = False

    def received(self) -> dict[str, int]:
        if self.loaded:
            return super().received()
        written = self.recorder.topic_counts
        return {topic: written.get(name, 0) for name, topic in self._names.items()}

    def load(self, path: Path | None = None) -> None:
        """Read the closed bag (``path``, default the recorder's)."""
        with BagReader(path or self.recorder.bag_path) as reader:
            for message in reader.messages():
                topic = self._names.get(message.topic)
                if topic is not None:
                    self.raw[topic].append(bytes(message.rawdata))
        self.loaded = True
