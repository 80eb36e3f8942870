"""The player node: replay a bag to subscribers with its timing, QoS and /clock."""
import os
import subprocess
import sys
import time
import uuid

import pytest

from conftest import spin_until

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from gyrocompass_ros.bag import BagError, BagWriter  # noqa: E402
from gyrocompass_ros.nodes.player import Player  # noqa: E402

pytestmark = pytest.mark.ros
# The bag's topics live in a namespace of this run's own, so that concurrent test runs
# sharing a domain id cannot mix their traffic; the player's /clock is remapped there.
NS = f'/test_{uuid.uuid4().hex[:12]}'
TILT, HEADING, CLOCK = f'{NS}/platform/tilt', f'{NS}/alignment/heading_deg', f'{NS}/clock'
T0_NS = 1_700_000_000 * 10**9
TILT_STEP_NS = 20_000_000           # 50 tilt messages over 0.98 s
N_TILT = 50
HEADING_EVERY = 5                   # one heading_deg per 5 tilts (10 in all)
RECORDED_CLOCK_OFFSET_NS = 3600 * 10**9
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def offered(durability):
    infinite = {'sec': 9223372036, 'nsec': 854775807}
    return [{'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
             'durability': durability, 'deadline': infinite, 'lifespan': infinite,
             'liveliness': 'automatic', 'liveliness_lease_duration': infinite,
             'avoid_ros_namespace_conventions': False}]


def stamp(ns):
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(ns, 10**9)
    return msg.clock


def ns(time_msg):
    return time_msg.sec * 10**9 + time_msg.nanosec


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """Tilt at 50 Hz, a latched heading_deg at 10 Hz and a recorded /clock that the
    player must not replay when it publishes its own."""
    path = tmp_path_factory.mktemp('player') / 'bag'
    with BagWriter(path) as writer:
        writer.add_topic(TILT, 'geometry_msgs/msg/Vector3Stamped',
                         offered_qos_profiles=offered('volatile'))
        writer.add_topic(HEADING, 'std_msgs/msg/Float64',
                         offered_qos_profiles=offered('transient_local'))
        writer.add_topic(CLOCK, 'rosgraph_msgs/msg/Clock',
                         offered_qos_profiles=offered('volatile'))
        for i in range(N_TILT):
            t = T0_NS + i * TILT_STEP_NS
            writer.write(CLOCK, t, serialize_message(
                Clock(clock=stamp(t + RECORDED_CLOCK_OFFSET_NS))))
            msg = Vector3Stamped()
            msg.header.stamp = stamp(t)
            msg.vector.x = float(i)
            writer.write(TILT, t, serialize_message(msg))
            if i % HEADING_EVERY == 0:
                writer.write(HEADING, t, serialize_message(Float64(data=float(i))))
    return path


class Listener(Node):
    """Keeps what arrives on the replayed topics, with the wall time of arrival."""

    def __init__(self, context, name='listener'):
        super().__init__(name, context=context)
        self.tilt, self.tilt_wall, self.heading, self.clock = [], [], [], []
        self.create_subscription(Vector3Stamped, TILT, self._on_tilt, RELIABLE)
        self.create_subscription(Float64, HEADING, lambda m: self.heading.append(m.data),
                                 LATCHED)
        self.create_subscription(Clock, CLOCK, lambda m: self.clock.append(ns(m.clock)),
                                 RELIABLE)

    def _on_tilt(self, msg):
        self.tilt.append(msg)
        self.tilt_wall.append(time.monotonic())


def play(ros_context, executor, bag, **params):
    listener = Listener(ros_context)
    overrides = [Parameter('bag', value=str(bag)), Parameter('wait_for_subscribers', value=3)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    player = Player(context=ros_context, parameter_overrides=overrides,
                    cli_args=['--ros-args', '-r', f'/clock:={CLOCK}'])
    executor.add_node(listener)
    executor.add_node(player)
    return player, listener


def test_replay_keeps_counts_order_values_and_clock(ros_context, executor, bag):
    player, listener = play(ros_context, executor, bag, rate=2.0, publish_clock=True)
    assert spin_until(executor, lambda: player.finished.done()
                      and len(listener.tilt) == N_TILT, 15), len(listener.tilt)
    assert spin_until(executor, lambda: len(listener.heading) == N_TILT // HEADING_EVERY, 20.0)
    assert player.finished.result() == N_TILT + N_TILT // HEADING_EVERY
    assert [m.vector.x for m in listener.tilt] == [float(i) for i in range(N_TILT)]
    assert [ns(m.header.stamp) for m in listener.tilt] == \
        [T0_NS + i * TILT_STEP_NS for i in range(N_TILT)]
    assert listener.heading == [float(i) for i in range(0, N_TILT, HEADING_EVERY)]
    end_ns = T0_NS + (N_TILT - 1) * TILT_STEP_NS
    assert spin_until(executor, lambda: listener.clock and listener.clock[-1] == end_ns, 20.0)
    clock = listener.clock
    assert clock == sorted(clock), 'the published /clock went backwards'
    assert T0_NS <= clock[0] and clock[-1] == end_ns   # bag time, not the recorded /clock
    assert len(clock) >= 10


@pytest.mark.parametrize('rate', [1.0, 4.0])
def test_rate_scales_the_recorded_spacing(ros_context, executor, bag, rate):
    player, listener = play(ros_context, executor, bag, rate=rate,
                            topics=[TILT], wait_for_subscribers=1)
    assert spin_until(executor, lambda: len(listener.tilt) == N_TILT, 15)
    span_s = (N_TILT - 1) * TILT_STEP_NS * 1e-9 / rate
    wall_s = listener.tilt_wall[-1] - listener.tilt_wall[0]
    assert span_s - 0.05 <= wall_s <= span_s + 0.5
    assert listener.clock == [] and listener.heading == []   # only the chosen topic


def test_start_offset_and_latched_replay(ros_context, executor, bag):
    player, listener = play(ros_context, executor, bag, rate=5.0, start_offset_s=0.5,
                            wait_for_subscribers=2, topics=[TILT, HEADING])
    assert spin_until(executor, player.finished.done, 15)
    assert spin_until(executor, lambda: len(listener.tilt) == N_TILT - 25, 20.0)
    assert listener.tilt[0].vector.x == 25.0
    # heading_deg is replayed transient-local (depth 1): a late subscriber gets the last.
    late = Node('late', context=ros_context)
    got = []
    late.create_subscription(Float64, HEADING, lambda m: got.append(m.data), LATCHED)
    executor.add_node(late)
    assert spin_until(executor, lambda: got, 10)
    assert got == [45.0]


def test_loop_starts_again(ros_context, executor, bag):
    player, listener = play(ros_context, executor, bag, rate=20.0, loop=True,
                            topics=[TILT], wait_for_subscribers=1)
    assert spin_until(executor, lambda: len(listener.tilt) >= 2 * N_TILT + 1, 15)
    values = [m.vector.x for m in listener.tilt]
    assert values[:2 * N_TILT + 1] == [float(i % N_TILT) for i in range(2 * N_TILT + 1)]
    assert not player.finished.done()


def test_unknown_topic_is_refused(ros_context, bag):
    with pytest.raises(BagError, match='no topic /nope in the bag'):
        Player(context=ros_context, parameter_overrides=[
            Parameter('bag', value=str(bag)), Parameter('topics', value=['/nope'])])


def run_player(ros_context, *params):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()))
    args = [x for p in params for x in ('-p', p)]
    return subprocess.run([sys.executable, '-m', 'gyrocompass_ros.nodes.player',
                           '--ros-args', *args], env=env, capture_output=True, text=True,
                          timeout=30)


def test_main_plays_to_the_end_and_exits(ros_context, bag):
    done = run_player(ros_context, f'bag:={bag}', 'rate:=10')
    assert done.returncode == 0, done.stderr
    assert f'playback of {bag} done: {N_TILT * 2 + N_TILT // HEADING_EVERY} messages' \
        in done.stderr


def test_main_refuses_a_missing_bag_in_one_line(ros_context, tmp_path):
    missing = run_player(ros_context, f'bag:={tmp_path / "nothing"}')
    assert missing.returncode == 1
    [line] = missing.stderr.strip().splitlines()
    assert 'no such bag' in line
