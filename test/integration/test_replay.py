"""A sample bag played by the player into the alignment node reproduces the live run.

The sample bags (``bags/``) hold the sensor topics, the simulator's ``/clock`` and what
the alignment node published while they were recorded live.  Here the player replays
``/clock`` and the three sensor topics into a fresh alignment node (``use_sim_time``),
all in one executor and in a namespace of the test's own (the bag's absolute topics are
remapped into it).  The node must take every sample and publish, at every stamp, the
heading that ``analyze`` computes offline from the same bag and that the node published
live -- to 1e-9 rad: the same samples go through the same core code in the same order.

The player replays the recorded ``/clock`` rather than publishing its own from the bag
time: the sample bags are stamped with the recorder's wall clock (see
``scripts/make_sample_bags.py``), while the recorded ``/clock`` is the simulation time
the live node ran on.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import spin_until

rclpy = pytest.importorskip('rclpy')

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from gyrocompass_ros.analysis.replay import analyze  # noqa: E402
from gyrocompass_ros.analysis.replay.bag_replay import read_streams  # noqa: E402
from gyrocompass_ros.bag import BagReader  # noqa: E402
from gyrocompass_ros.core.params import AlignmentParams  # noqa: E402
from gyrocompass_ros.core.rep103 import quaternion_to_heading  # noqa: E402
from gyrocompass_ros.nodes.alignment import AlignmentNode  # noqa: E402
from gyrocompass_ros.nodes.qos import heading_qos  # noqa: E402
from gyrocompass_ros.nodes.player import Player  # noqa: E402

pytestmark = pytest.mark.ros
BAGS = Path(__file__).resolve().parents[2] / 'bags'
REPLAYED = ('/clock', '/platform/tilt', '/platform/integrator_velocity', '/platform/gimbal')
RATE = 100.0               # the bags span the simulated time (recorded on sim time): 100x
TOLERANCE_RAD = 1e-9


class HeadingLog(Node):
    """Every ``alignment/heading`` the node publishes, by stamp [ns] -> heading [rad]."""

    def __init__(self, context, where):
        super().__init__('heading_log', context=context, **where)
        self.heading = {}
        latched = heading_qos()
        deep = QoSProfile(depth=5000, reliability=latched.reliability, durability=latched.durability)
        self.create_subscription(Imu, 'alignment/heading', self._on_heading, deep)

    def _on_heading(self, msg):
        q = msg.orientation
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        self.heading[stamp] = float(quaternion_to_heading((q.x, q.y, q.z, q.w)))


@pytest.mark.parametrize('bag, method', [('paper_two_position', 'kalman_two_position'),
                                         ('paper_double', 'double')])
def test_player_into_alignment_reproduces_offline_and_live(ros_context, executor, private_ns,
                                                           bag, method):
    streams = read_streams(BAGS / bag)
    extra = {}
    results = {r.label: r for r in analyze.run_methods(streams, AlignmentParams(**extra), [method])}
    offline, live = results[method].trace, results[analyze.LIVE_LABEL].trace

    ns = private_ns['namespace']
    remaps = [x for topic in REPLAYED for x in ('-r', f'{topic}:={ns}{topic}')]
    log = HeadingLog(ros_context, private_ns)
    alignment = AlignmentNode(context=ros_context, **private_ns, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('method', value=method)]
        + [Parameter(k, value=v) for k, v in extra.items()])
    # the alignment's three sensor subscriptions and its /clock subscription
    player = Player(context=ros_context, cli_args=['--ros-args', *remaps], parameter_overrides=[
        Parameter('bag', value=str(BAGS / bag)), Parameter('rate', value=RATE),
        Parameter('topics', value=list(REPLAYED)), Parameter('wait_for_subscribers', value=4)])
    for node in (log, alignment, player):
        executor.add_node(node)
    final = int(streams.stamp_ns[-1])
    n = len(streams)
    with BagReader(BAGS / bag) as reader:
        wall = (reader.end_ns - reader.start_ns) * 1e-9       # recorded at 50x
    assert spin_until(executor, lambda: alignment.samples >= n and final in log.heading,
                      20.0 + 3.0 * wall / RATE), (
        f'fed {alignment.samples} of {n} samples, rejected {dict(alignment.rejected)}')
    player.close()
    assert alignment.rejected_samples == 0 and alignment.unmatched == 0

    index = {int(s): i for i, s in enumerate(streams.stamp_ns)}
    stamps = sorted(log.heading)
    i = np.array([index[s] for s in stamps])
    replayed = np.array([log.heading[s] for s in stamps])
    for name, reference in (('offline', offline), ('live', live)):
        ref = reference.heading[i, 0]
        assert np.all(np.isfinite(ref)), f'the replay published where the {name} run did not'
        diff = np.abs(np.angle(np.exp(1j * (replayed - ref))))
        assert diff.max() <= TOLERANCE_RAD, f'{name}: {np.degrees(diff.max()):.2e} deg apart'
    assert len(stamps) >= np.isfinite(offline.heading[:, 0]).sum() - 2      # latched, depth 1
    got, want = alignment.estimator.time_aligned, offline.time_aligned      # None: never aligned
    assert (got is None and want is None) or math.isclose(got, want, abs_tol=1e-9)
    assert abs(math.remainder(alignment.heading - offline.heading[-1, 0], 2 * math.pi)) <= TOLERANCE_RAD

