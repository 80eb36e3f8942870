"""Node ``recorder``: record topics into a rosbag2 bag with MCAP storage.

Subscriptions are serialized (``raw=True``): the CDR bytes are written as received,
stamped with the node's clock (so ``use_sim_time`` stamps them with ``/clock``).  Topics
are found through the graph API as their publishers appear; each subscription's QoS is
adapted to the publishers' offers as rosbag2 does (reliable if all offer reliable,
transient-local if all offer it, so the latched heading topics are recorded too) and
the offered profiles are stored in the bag.  SIGINT, SIGTERM and rclpy shutdown all
finalise the bag (summary, footer, ``metadata.yaml``).

Parameters
----------
output_dir : str
    Bag directory to create; default ``bags/rec_YYYYmmdd_HHMMSS`` under the current
    directory.  An existing directory is never overwritten.
topics : string array
    Topics to record; default every topic of the contract (DESIGN.md §4) that appears.
compression : str
    MCAP chunk compression: ``none``, ``zstd`` or ``lz4``.
split_size_mb, split_duration_s : float
    Start a new file at this size / span of message time; 0 never splits.
flush_period_s : float
    Longest time a received message stays in memory (what a SIGKILL can lose).
discovery_period_s : float
    How often the graph is searched for topics not yet recorded.
queue_depth : int
    Depth of each subscription's history.
take_batch : int
    Messages of a topic written per executor callback (1: one each, stamped at its own callback;
    more: the ones waiting behind it too, stamped alike).
"""
from __future__ import annotations

import datetime
import importlib
import threading
import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gyrocompass_ros.bag import BagError, BagWriter
from gyrocompass_ros.contract import CONTRACT_TOPICS
from gyrocompass_ros.nodes.lifecycle import guard_clock, run_node
from gyrocompass_ros.nodes.options import NODE_SCHEMAS, RecorderParams
from gyrocompass_ros.nodes.ros_params import declare_schema

NODE_NAME = 'recorder'
DRAIN_QUIET_S = 0.05     # a round without messages this long ends the drain ...
DRAIN_TIMEOUT_S = 1.0    # ... which never lasts longer than this


def message_class(msgtype: str):
    """Import the Python class of a message type such as ``'std_msgs/msg/Float64'``."""
    package, interface, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{interface}'), name)


def qos_to_dict(qos: QoSProfile) -> dict:
    """A QoS profile in rosbag2's metadata form (version 9)."""
    def duration(d):
        sec, nsec = divmod(d.nanoseconds, 10**9)
        return {'sec': sec, 'nsec': nsec}
    return {
        'history': qos.history.name.lower(),
        'depth': qos.depth,
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': duration(qos.deadline),
        'lifespan': duration(qos.lifespan),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': duration(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': qos.avoid_ros_namespace_conventions,
    }


def adapted_qos(offers, depth: int) -> QoSProfile:
    """A subscription QoS that matches every offered profile (rosbag2's rule).

    Reliable when all publishers are reliable, transient-local when all are
    transient-local; otherwise best effort / volatile, which match anything.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=(ReliabilityPolicy.RELIABLE
                     if all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL
                    if all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
                    else DurabilityPolicy.VOLATILE))


def default_output_dir(now: datetime.datetime | None = None) -> Path:
    """A fresh ``bags/rec_YYYYmmdd_HHMMSS[_N]`` directory name under the cwd."""
    now = now or datetime.datetime.now()
    base = Path.cwd() / 'bags' / now.strftime('rec_%Y%m%d_%H%M%S')
    path, n = base, 1
    while path.exists():
        path, n = base.with_name(f'{base.name}_{n}'), n + 1
    return path


class Recorder(Node):
    """Record topics into a bag; see the module docstring for the parameters.

    Attributes
    ----------
    error : str or None
        Why writing stopped (e.g. the disk is full); the node then records nothing
        more and ``main`` exits with status 1 after finalising what it can.

    Raises
    ------
    BagError
        If the output directory exists or cannot be created.
    ParameterError
        If a parameter is invalid (the message names it).
    """

    SCHEMAS = NODE_SCHEMAS[NODE_NAME]
    USAGE = """Record topics into a rosbag2 bag (metadata.yaml version 9, MCAP storage):
the CDR bytes as received, stamped with the node clock (use_sim_time:=true stamps
them with /clock).  SIGINT/SIGTERM finalise the bag; a killed recording is
recovered with `ros2 run gyrocompass_ros recover <bag>`."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        o = self.options = declare_schema(self, RecorderParams)
        self._depth = o.queue_depth
        self.error: str | None = None
        self.bag_path = Path(o.output_dir) if o.output_dir else default_output_dir()
        self._writer = BagWriter(
            self.bag_path, compression=o.compression,
            split_size_bytes=int(o.split_size_mb * 1024 * 1024),
            split_duration_ns=int(o.split_duration_s * 1e9),
            flush_interval_s=o.flush_period_s)
        self._lock = threading.Lock()
        self._wanted = {self.resolve_topic_name(t) for t in (o.topics or CONTRACT_TOPICS)}
        self._recorded = {}
        self._publisher_counts: dict[str, int] = {}   # DDS-matched publishers per topic
        self.context.on_shutdown(self.close)
        # housekeeping runs on wall time: with use_sim_time the node clock stands still
        # until the first /clock, and a simulator waiting for subscribers sends none
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(o.flush_period_s, self._flush, clock=steady)
        self._discovery = self.create_timer(o.discovery_period_s, self._discover, clock=steady)
        self.clock_guard = guard_clock(self)    # on sim time a negative /clock is refused
        self.get_logger().info(f'recording into {self.bag_path}')
        self._discover()

    @property
    def recorded_topics(self) -> list[str]:
        """Topics subscribed to so far."""
        return sorted(self._recorded)

    @property
    def topic_counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return self._writer.topic_counts

    @property
    def message_count(self) -> int:
        """Messages written."""
        return self._writer.message_count

    def close(self) -> None:
        """Finalise the bag and log what was recorded; later calls do nothing.

        If the bag cannot be finalised (the disk is full) it is left as a killed
        recorder leaves it, and one error line says how to recover it.
        """
        with self._lock:
            if self._writer.closed:
                return
            try:
                self._writer.close()
            except BagError as exc:
                self._fail(str(exc), log=self.error is None)
                return
        counts = ', '.join(f'{t}: {n}' for t, n in self._writer.topic_counts.items())
        self.get_logger().info(f'bag {self.bag_path} closed, {self._writer.message_count} '
                               f"messages ({counts or 'no topics'})")

    def _fail(self, error: str, log: bool = True) -> None:
        """Stop writing: one error line; ``main`` then finalises what it can."""
        if log:
            self.get_logger().error(error)
        if self.error is None:
            self.error = error

    def _write_failed(self, exc: OSError) -> None:
        """An OSError while writing (ENOSPC, EIO): close the bag up to what fitted."""
        self._fail(f'cannot write {self.bag_path}: {exc.strerror or exc}; stopped recording '
                   f'after {self._writer.message_count} messages')
        try:
            self._writer.close()      # the summary may still fit
        except BagError as close_exc:
            self.get_logger().error(str(close_exc))
        else:
            self.get_logger().error(f'bag {self.bag_path} finalised with the '
                                    f'{self._writer.message_count} messages written before')

    def _discover(self) -> None:
        """Subscribe to the wanted topics that have publishers now."""
        types = dict(self.get_topic_names_and_types())
        for topic in sorted(self._wanted - self._recorded.keys()):
            offers = self.get_publishers_info_by_topic(topic)
            if topic in types and offers:
                self._subscribe(topic, types[topic][0], offers)
        if self._wanted <= self._recorded.keys():
            self._discovery.cancel()

    def _subscribe(self, topic: str, msgtype: str, offers) -> None:
        profiles = [o.qos_profile for o in offers]
        hashes = {str(o.topic_type_hash) for o in offers}
        type_hash = hashes.pop() if len(hashes) == 1 else ''
        try:
            msg_class = message_class(msgtype)
            with self._lock:
                if self._writer.closed:
                    return
                self._writer.add_topic(
                    topic, msgtype, offered_qos_profiles=[qos_to_dict(q) for q in profiles],
                    type_hash=type_hash if type_hash.startswith('RIHS01_') else None)
        except (ImportError, AttributeError, ValueError, BagError) as exc:
            self.get_logger().warning(f"not recording '{topic}': {exc}")
            self._wanted.discard(topic)
            return
        self._recorded[topic] = self.create_subscription(
            msg_class, topic, self._writer_callback(topic),
            adapted_qos(profiles, self._depth), raw=True,
            event_callbacks=SubscriptionEventCallbacks(matched=self._matched_callback(topic)))
        self.get_logger().info(f"recording '{topic}' ({msgtype})")

    def _matched_callback(self, topic: str):
        """Report a recorded topic that loses its last publisher, or gets one back; the
        subscription stays, so a publisher that comes back is recorded again.  Info lines:
        a recorded run's publishers all leave at its end."""
        def on_matched(info) -> None:
            before = self._publisher_counts.get(topic)
            self._publisher_counts[topic] = info.current_count
            count = self._writer.topic_counts.get(topic, 0)
            if before is None:
                self.get_logger().debug(f"'{topic}': {info.current_count} publisher(s) matched")
            elif info.current_count == 0 and before:
                self.get_logger().info(f"'{topic}' has no publisher left after {count} "
                                       f'messages; recording on')
            elif info.current_count > 0 and before == 0:
                self.get_logger().info(f"'{topic}' has a publisher again ({count} messages so far)")
        return on_matched

    def _writer_callback(self, topic: str):
        clock, write, lock = self.get_clock(), self._writer.write, self._lock

        def on_message(data: bytes, info: dict) -> None:
            with lock:
                if not self._writer.closed:
                    try:
                        now = clock.now().nanoseconds
                        write(topic, now, data, info['source_timestamp'])
                        self._take_waiting(topic, now)
                    except OSError as exc:
                        self._write_failed(exc)
        return on_message

    def _take_waiting(self, topic: str, now: int) -> None:
        """With ``take_batch`` > 1, write the messages waiting behind the one the executor took (up to
        ``take_batch - 1``), stamped with the same time: one executor round per batch instead of per
        message (an IMU at 200 Hz and 50x sends 10,000 a second, and an executor round costs more
        than writing one), written with one ``write_many``."""
        sub = self._recorded.get(topic)
        if sub is None or self.options.take_batch <= 1:
            return
        data, published = [], []
        handle, msg_type = sub.handle, sub.msg_type
        with handle:
            take = handle.take_message
            for _ in range(self.options.take_batch - 1):
                taken = take(msg_type, True)
                if taken is None:
                    break
                data.append(taken[0])
                published.append(taken[1]['source_timestamp'])
        self._writer.write_many(topic, now, data, published)

    def _flush(self) -> None:
        """Hand buffered messages to the OS even while the topics are quiet."""
        with self._lock:
            if not self._writer.closed:
                try:
                    self._writer.flush()
                except OSError as exc:
                    self._write_failed(exc)


def _drain(executor, recorder: Recorder) -> None:
    """Take what the subscriptions still hold: spin until two quiet rounds or a deadline."""
    deadline = time.monotonic() + DRAIN_TIMEOUT_S
    quiet = 0
    while quiet < 2 and time.monotonic() < deadline and recorder.error is None:
        before = recorder.message_count
        executor.spin_once(timeout_sec=DRAIN_QUIET_S)
        quiet = quiet + 1 if recorder.message_count == before else 0


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM or rclpy shutdown, then finalise the bag.

    The signals only stop the spinning (rclpy's own handlers would shut the context
    down at once): what the subscriptions hold at that moment is still written, then
    the bag is closed.  Exit status 0, or 1 with one error line when a parameter is
    refused, the bag cannot be created, or writing failed (e.g. the disk is full;
    the bag is then finalised up to what fitted, or left recoverable and said so).
    """
    # ParameterError is a ValueError
    return run_node(Recorder, NODE_NAME, args, done=lambda recorder: recorder.error is not None,
                    after_spin=_drain, errors=(BagError, ValueError), level='error',
                    exit_status=lambda recorder: 1 if recorder.error is not None else 0)


if __name__ == '__main__':
    raise SystemExit(main())
