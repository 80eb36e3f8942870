"""Node ``player``: replay a rosbag2 bag onto its original topics.

Messages are published serialized, exactly as recorded (no decoding), at their
recorded spacing divided by ``rate``.  Each topic's publisher takes the QoS its
original publishers offered (reliability and durability; so the heading topics are
replayed transient-local), with depth 1 for transient-local topics (the latest value,
as the contract publishes them) and a deep queue otherwise.

Parameters
----------
bag : str
    Bag directory or ``.mcap`` file (required).
rate : float
    Playback speed factor; 2.0 plays twice as fast.
publish_clock : bool
    Publish ``/clock`` with the bag's time (a recorded topic that would be published
    on the same name is then not replayed): before each batch of messages, the stamp
    of its last message, and at ``clock_rate_hz`` in between.
clock_rate_hz : float
    Rate of the ``/clock`` messages between bag messages.
start_offset_s : float
    Skip this much of the bag's beginning.
loop : bool
    Start again at the end instead of stopping.
topics : string array
    Replay only these topics (default all).
wait_for_subscribers : int
    Hold playback until this many subscriptions, summed over the replayed topics and
    ``/clock``, are matched (DDS matched events, so nothing is lost to discovery).
"""
from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg

from gyrocompass_ros.bag import BagError, BagReader
from gyrocompass_ros.contract import CLOCK_TOPIC
from gyrocompass_ros.nodes.lifecycle import run_node
from gyrocompass_ros.nodes.options import NODE_SCHEMAS, PlayerParams
from gyrocompass_ros.nodes.recorder import message_class
from gyrocompass_ros.nodes.ros_params import declare_schema

NODE_NAME = 'player'


TICK_S = 0.001
TICK_BUDGET = 500        # most messages one tick publishes, so a signal is seen between ticks
VOLATILE_DEPTH = 1000
CLOCK_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def offered_qos(profiles) -> QoSProfile:
    """The QoS to replay a topic with, from its recorded offered profiles.

    Parameters
    ----------
    profiles : list of dict
        Offered profiles in rosbag2's version-9 form.

    Returns
    -------
    QoSProfile
        Reliable unless every original publisher was best effort; transient-local
        (depth 1) if they all were, volatile (depth 1000) otherwise.
    """
    reliabilities = {p['reliability'] for p in profiles}
    durabilities = {p['durability'] for p in profiles}
    transient = durabilities == {'transient_local'}
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1 if transient else VOLATILE_DEPTH,
        reliability=(ReliabilityPolicy.BEST_EFFORT if reliabilities == {'best_effort'}
                     else ReliabilityPolicy.RELIABLE),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE))


class Player(Node):
    """Replay a bag; see the module docstring for the parameters.

    The node does its work in a timer, so it runs in any executor next to other
    nodes.

    Attributes
    ----------
    finished : rclpy.task.Future
        Done, with the number of messages published, at the end of the bag (never
        with ``loop``).
    published : int
        Messages published so far (``/clock`` not counted).

    Raises
    ------
    BagError
        If the bag cannot be read or lacks a requested topic.
    ValueError
        If a parameter is invalid (a ParameterError names it).
    """

    SCHEMAS = NODE_SCHEMAS[NODE_NAME]
    USAGE = """Replay a rosbag2 bag onto its original topics: the recorded bytes at the
recorded spacing divided by rate, with the QoS the original publishers offered
(the heading topics transient-local)."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        o = declare_schema(self, PlayerParams)
        bag = o.bag
        self._rate = o.rate
        self._publish_clock = o.publish_clock
        clock_rate_hz = o.clock_rate_hz
        start_offset_s = o.start_offset_s
        self._loop = o.loop
        topics = list(o.topics)
        self._wait_for = o.wait_for_subscribers
        if not bag:
            raise ValueError("parameter 'bag' is required: the bag directory or .mcap file")

        self._reader = BagReader(bag)
        for warning in self._reader.warnings:
            self.get_logger().warning(warning)
        try:
            self._topics = self._replayed_topics(topics)
            self._matched = dict.fromkeys(self._topics, 0)
            self._replay_publishers = {
                t: self._create_replay_publisher(t, self._reader.topics[t].msgtype,
                                                 self._reader.topics[t].offered_qos_profiles)
                for t in self._topics}
        except BagError:
            self._reader.close()
            raise
        self._clock_pub = None
        if self._publish_clock:
            self._matched[CLOCK_TOPIC] = 0
            self._clock_pub = self.create_publisher(
                ClockMsg, CLOCK_TOPIC, CLOCK_QOS,
                event_callbacks=PublisherEventCallbacks(matched=self._on_matched(CLOCK_TOPIC)))
        self._clock_period = 1.0 / clock_rate_hz
        self._bag_t0 = self._reader.start_ns + int(start_offset_s * 1e9)
        self.published = 0
        self.finished = Future()
        self._messages = None
        self._next = None
        self._pass_start = 0
        self._wall_t0 = 0.0
        self._last_clock_wall = 0.0
        self._waiting_logged = False
        self.create_timer(TICK_S, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def close(self) -> None:
        """Release the bag."""
        self._reader.close()

    def wait_for_acks(self, timeout_s: float = 2.0) -> None:
        """Wait until reliable subscribers have acknowledged everything published, at most
        ``timeout_s`` in all."""
        deadline = time.monotonic() + timeout_s
        for pub in self._replay_publishers.values():
            left = deadline - time.monotonic()
            if left <= 0:
                return
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def _on_matched(self, topic):
        def on_matched(info):
            self._matched[topic] = info.current_count
        return on_matched

    def _replayed_topics(self, requested) -> list[str]:
        available = self._reader.topics
        if missing := [t for t in requested or () if t not in available]:
            raise BagError(f"{self._reader.path}: no topic {', '.join(missing)} in the bag "
                           f"(it has {', '.join(available)})")
        clock = self.resolve_topic_name(CLOCK_TOPIC)   # remapping included
        return [t for t in requested or available
                if not (self._publish_clock and self.resolve_topic_name(t) == clock)]

    def _create_replay_publisher(self, topic, msgtype, offered_profiles):
        try:
            msg_class = message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as exc:
            raise BagError(f"cannot replay '{topic}': no Python type {msgtype} "
                           f'({exc})') from None
        return self.create_publisher(
            msg_class, topic, offered_qos(offered_profiles),
            event_callbacks=PublisherEventCallbacks(matched=self._on_matched(topic)))

    def _start(self) -> None:
        self._messages = self._reader.messages(self._topics, start_ns=self._bag_t0)
        self._next = next(self._messages, None)
        self._pass_start = self.published
        self._wall_t0 = time.monotonic()
        self.get_logger().info(
            f'playing {self._reader.path} ({", ".join(self._topics)}) at rate {self._rate:g}')

    def _tick(self) -> None:
        if self.finished.done():
            return
        if self._messages is None:
            if sum(self._matched.values()) < self._wait_for:
                if not self._waiting_logged:
                    self.get_logger().info(f'waiting for {self._wait_for} subscriptions')
                    self._waiting_logged = True
                return
            self._start()
        now = time.monotonic()
        playback_ns = self._bag_t0 + int((now - self._wall_t0) * self._rate * 1e9)
        due = []
        while (self._next is not None and self._next.timestamp_ns <= playback_ns
               and len(due) < TICK_BUDGET):
            due.append(self._next)
            self._next = next(self._messages, None)
        if self._clock_pub is not None and (
                due or now - self._last_clock_wall >= self._clock_period):
            self._publish_clock_at(due[-1].timestamp_ns if due else playback_ns)
            self._last_clock_wall = now
        for m in due:
            self._replay_publishers[m.topic].publish(m.rawdata)
        self.published += len(due)
        if self._next is None:
            self._end_of_bag()

    def _publish_clock_at(self, stamp_ns: int) -> None:
        msg = ClockMsg()
        msg.clock.sec, msg.clock.nanosec = divmod(stamp_ns, 10**9)
        self._clock_pub.publish(msg)

    def _end_of_bag(self) -> None:
        if self._loop and self.published > self._pass_start:
            self.get_logger().info(f'end of bag after {self.published} messages; looping')
            self._start()
            return
        self.get_logger().info(f'playback of {self._reader.path} done: '
                               f'{self.published} messages published')
        self.finished.set_result(self.published)


def main(args=None) -> int:
    """Play the bag until its end (forever with ``loop``) or SIGINT/SIGTERM (exit 0);
    a refused parameter or an unreadable bag is one error line and exit status 1."""
    def acknowledged(executor, player):
        if player.finished.done():
            player.wait_for_acks()
    return run_node(Player, NODE_NAME, args, done=lambda player: player.finished.done(),
                    after_spin=acknowledged, errors=(BagError, ValueError), level='error')


if __name__ == '__main__':
    raise SystemExit(main())
