"""Simulator and alignment as separate nodes over real DDS, one executor, the paper case.

The simulator runs on its own pacing (large real-time factor) and publishes /clock; the
alignment node runs on sim time, commands the turn through ``platform/index`` and
publishes its heading; a collector keeps ``sim/truth/heading`` and ``alignment/heading``,
which are compared stamp by stamp.  The physics limits are those of the core tests
(test_estimators.py): two-position Kalman within 0.12 deg from 2 min on, double
gyrocompassing ~0.16 deg at course 30 deg with the paper's gains.
"""
import math

import numpy as np
import pytest

from conftest import spin_until

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402

from gyrocompass_ros.core.rep103 import quaternion_to_heading  # noqa: E402
from gyrocompass_ros.main_job.runner import PaceGovernor  # noqa: E402
from gyrocompass_ros.nodes.alignment import AlignmentNode  # noqa: E402
from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator  # noqa: E402
from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos  # noqa: E402

pytestmark = pytest.mark.ros
RATE = 200.0       # real-time factor (the governor holds the simulator back on a busy machine)


def seconds(stamp):
    return round(stamp.sec + stamp.nanosec * 1e-9, 6)


def imu_heading(msg: Imu) -> float:
    q = msg.orientation
    return float(quaternion_to_heading((q.x, q.y, q.z, q.w)))


class Collector(Node):
    """True and estimated heading by stamp [rad], the estimate's published sigma, diagnostics."""

    def __init__(self, context, where):
        super().__init__('collector', context=context, **where)
        self.truth, self.estimate, self.sigma, self.diags = {}, {}, {}, []
        latched = heading_qos()
        deep = QoSProfile(depth=5000, reliability=latched.reliability, durability=latched.durability)
        self.create_subscription(Imu, 'sim/truth/heading', self._on_truth, sensor_qos())
        self.create_subscription(Imu, 'alignment/heading', self._on_estimate, deep)
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 100)
        # last: the simulator waits for it (and the alignment's) before stepping
        self.create_subscription(Vector3Stamped, 'platform/integrator_velocity', lambda m: None,
                                 sensor_qos())

    def _on_truth(self, msg):
        self.truth[seconds(msg.header.stamp)] = imu_heading(msg)

    def _on_estimate(self, msg):
        t = seconds(msg.header.stamp)
        self.estimate[t] = imu_heading(msg)
        self.sigma[t] = math.sqrt(msg.orientation_covariance[8])

    def errors(self):
        """Stamps, error (estimate - truth, wrapped) and published sigma, in degrees."""
        t = np.array(sorted(set(self.truth) & set(self.estimate)))
        err = np.array([math.remainder(self.estimate[s] - self.truth[s], 2 * math.pi) for s in t])
        return t, np.degrees(err), np.degrees([self.sigma[s] for s in t])


def run(ros_context, executor, private_ns, method, sim_duration_s):
    """Simulator + alignment (+ collector) until every sample was aligned and reported."""
    collector = Collector(ros_context, private_ns)
    alignment = AlignmentNode(context=ros_context, **private_ns, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('method', value=method)])
    sim = PlatformSimulator(context=ros_context, **private_ns, parameter_overrides=[
        Parameter('real_time_factor', value=RATE), Parameter('duration_s', value=sim_duration_s),
        Parameter('wait_for_subscribers', value=2)])
    for node in (collector, alignment, sim):
        executor.add_node(node)
    n = int(round(sim_duration_s / sim.model.h)) + 1
    governor = PaceGovernor(sim, alignment, RATE)

    def done():
        governor()                  # turn commands on time even when concurrent runs load the CPU
        return (sim.finished and alignment.samples >= n and len(collector.truth) >= n
                and sim_duration_s in collector.estimate)
    assert spin_until(executor, done, 30.0 + 3.0 * sim_duration_s / RATE), (
        f'incomplete: t = {sim.t}, fed {alignment.samples} of {n}, rejected {dict(alignment.rejected)}, '
        f'{alignment.diagnostic_status().message}, index {alignment.index.status}')
    print(f'{method}: index {alignment.index.status}, held back {governor.holds} times')
    assert alignment.rejected_samples == 0 and alignment.unmatched == 0
    return alignment, collector


def test_two_position_kalman_over_dds(ros_context, executor, private_ns):
    """Within 0.12 deg of sim/truth/heading and of 3 published sigma from 2 min on; OK."""
    alignment, col = run(ros_context, executor, private_ns, 'kalman_two_position', 150.0)
    t, err, sigma = col.errors()
    late = t >= 120.0
    assert late.sum() >= 60
    assert np.abs(err[late]).max() <= 0.12, f'max error {np.abs(err[late]).max():.3f} deg'
    assert np.all(np.abs(err[late]) <= 3 * sigma[late]), f'max error/sigma {np.max(np.abs(err / sigma)):.2f}'
    assert np.all(sigma[late] < 0.1)                       # aligned: the estimator's own sigma
    assert alignment.aligned and alignment.estimator.time_aligned < 120.0
    assert alignment.estimator.first_turn_seen_s is not None      # the node commanded the turn
    # OK once aligned (later WARN is allowed: 'inputs stopped' when the simulation ends)
    assert spin_until(executor, lambda: any(d.status[0].level == DiagnosticStatus.OK for d in col.diags),
                      20.0), sorted({(d.status[0].level, d.status[0].message[:60]) for d in col.diags})[:12]


def test_double_gyrocompassing_over_dds(ros_context, executor, private_ns):
    """The paper's 15 min (+30 s for the turn command's latency over ROS): <= 0.2 deg."""
    alignment, col = run(ros_context, executor, private_ns, 'double', 930.0)
    t, err, sigma = col.errors()
    assert t[0] >= 898.0                                   # solved at the end of position 2
    assert abs(err[-1]) <= 0.2, f'final error {err[-1]:.3f} deg'
    assert np.abs(err).max() <= 0.2
    assert abs(err[-1]) <= 3 * sigma[-1]
    assert alignment.result == 'aligned'
