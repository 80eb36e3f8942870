"""The alignment node over real DDS, fed sample by sample by a test node that plays the platform.

The feeder publishes ``/clock`` and the three sensor topics from the core
:class:`~gyrocompass_ros.core.platform.PlatformModel` (one step at a time, waiting until
the node has taken each sample, so the runs are deterministic), serves ``platform/index``
by turning its model, and keeps what the node publishes.  Every test has a namespace of
its own (``/clock`` and ``/diagnostics`` remapped into it).
"""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import diag_values, feed, q_heading, seconds, spin_until, wait_diag

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.time import Time  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Imu  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from gyrocompass_ros.core.angles import heading_deg  # noqa: E402
from gyrocompass_ros.core.params import PlatformParams  # noqa: E402
from gyrocompass_ros.core.platform import PlatformModel  # noqa: E402
from gyrocompass_ros.core.schema import ParameterError  # noqa: E402
from gyrocompass_ros.core.units import DEG, DEG_PER_H  # noqa: E402
from gyrocompass_ros.nodes.alignment import AlignmentNode, heading_msg  # noqa: E402
from gyrocompass_ros.nodes.qos import heading_qos  # noqa: E402

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parents[2]
H = 0.5                                    # the paper's step [s]


# ---------------------------------------------------------------------------------- REP-103
@pytest.mark.parametrize('deg', [0.0, 30.0, 90.0, 180.0, 270.0, 359.9, 0.05, 123.456])
def test_rep103_heading_quaternion_round_trip(deg):
    """yaw = pi/2 - heading (ENU, counter-clockwise from east); the quaternion gives the
    heading back; heading_deg is in [0, 360)."""
    msg = heading_msg(Time().to_msg(), 'base_link', deg * DEG, 1e-4, 1e-4)
    q = msg.orientation
    assert q.x == 0.0 and q.y == 0.0 and q.w >= 0.0
    assert math.hypot(q.z, q.w) == pytest.approx(1.0)
    yaw = 2.0 * math.atan2(q.z, q.w)
    assert math.remainder(yaw - (math.pi / 2 - deg * DEG), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    back = heading_deg(q_heading(msg))
    assert math.remainder(back - deg, 360.0) == pytest.approx(0.0, abs=1e-9)
    assert 0.0 <= back < 360.0


def test_heading_deg_never_360():
    assert heading_deg(-1e-17) == 0.0
    assert heading_deg(2 * math.pi) == 0.0
    assert heading_deg(-90 * DEG) == pytest.approx(270.0)


# ---------------------------------------------------------------------------------- outputs
def test_outputs_covariance_and_rep103_over_dds(rig, executor):
    """Two-position Kalman through the turn: heading published at every sample with the
    sample's stamp; yaw variance pi^2 until aligned, then sigma^2; never all zero;
    heading_deg is the quaternion's heading; drift z is NaN; diagnostics say aligned."""
    node, feeder = rig({'method': 'kalman_two_position'})
    last = feed(executor, node, feeder, 161)                    # 80 s: turn at 40 s, aligned ~60 s
    feed(executor, node, feeder, 1)                             # which uses the sample at 80 s
    assert spin_until(executor, lambda: len(feeder.headings) >= 160 and len(feeder.degrees) >= 160, 20.0)
    assert feeder.index_calls == 1
    assert node.aligned, node.diagnostic_status().message
    t_aligned = node.estimator.t0 + node.estimator.time_aligned

    before = [m for m in feeder.headings if seconds(m.header.stamp) < t_aligned - 1e-6]
    after = [m for m in feeder.headings if seconds(m.header.stamp) >= t_aligned - 1e-6]
    assert len(before) > 50 and len(after) > 10
    for m in feeder.headings:
        cov = np.array(m.orientation_covariance)
        assert np.all(cov[[0, 4, 8]] > 0.0), cov
        assert m.angular_velocity_covariance[0] == -1.0
        assert m.linear_acceleration_covariance[0] == -1.0
        assert m.header.frame_id == 'base_link'
    assert all(m.orientation_covariance[8] == pytest.approx(math.pi ** 2) for m in before)
    sigma = math.sqrt(after[-1].orientation_covariance[8])
    assert sigma == pytest.approx(node.estimator.azimuth_sigma[0])
    assert sigma < 0.1 * DEG
    # one heading per sample, stamped like it (the first sample has no estimate)
    stamps = [seconds(m.header.stamp) for m in feeder.headings]
    assert stamps == pytest.approx(np.arange(1, 161) * H)

    # heading_deg is the same heading, sample by sample
    assert feeder.degrees == pytest.approx([heading_deg(q_heading(m)) for m in feeder.headings], abs=1e-9)
    assert 0.0 <= min(feeder.degrees) and max(feeder.degrees) < 360.0
    truth = math.degrees(last.vehicle_heading[0])
    assert abs(math.remainder(feeder.degrees[-1] - truth, 360.0)) < 0.2

    drift = feeder.drifts[-1]
    assert math.isnan(drift.vector.z) and drift.header.frame_id == 'platform'
    assert drift.vector.x == pytest.approx(3.0 * DEG_PER_H, abs=0.2 * DEG_PER_H)

    d = wait_diag(executor, feeder, lambda m: diag_values(m)['result'] == 'aligned')
    values = diag_values(d)
    assert d.status[0].level == DiagnosticStatus.OK
    assert values['phase'] == 'aligned' and values['method'] == 'kalman_two_position'
    assert values['variant'] == 'consistent' and float(values['heading_sigma_deg']) < 0.1
    assert float(values['time_aligned_s']) == pytest.approx(node.estimator.time_aligned, abs=0.01)
    for key in ('elapsed_s', 'heading_deg', 'rejected_samples', 'stale_topics'):
        assert key in values


def test_late_subscriber_gets_latest_heading(rig, executor, ros_context, private_ns):
    """Transient local: a subscription made after the heading was published gets the last one."""
    node, feeder = rig({'method': 'kalman_two_position'})
    feed(executor, node, feeder, 21)                   # headings of the samples at 0.5 ... 9.5 s
    late = Node('late', context=ros_context, **private_ns)
    executor.add_node(late)
    got, got_deg = [], []
    late.create_subscription(Imu, 'alignment/heading', got.append, heading_qos())
    late.create_subscription(Float64, 'alignment/heading_deg', lambda m: got_deg.append(m.data),
                             heading_qos())

    def complete():                 # the late one's message and the feeder's last ones arrived
        return got and got_deg and len(feeder.headings) == len(feeder.degrees) == 19
    assert spin_until(executor, complete, 20.0), 'late subscriber got nothing'
    assert len(got) == 1 and seconds(got[0].header.stamp) == pytest.approx(19 * H)
    assert got[0].orientation == feeder.headings[-1].orientation
    assert got_deg == [feeder.degrees[-1]]


# ---------------------------------------------------------------------------------- bad input
def test_bad_input_is_rejected_counted_and_harmless(rig, executor):
    """NaN tilt, Inf velocity, a gimbal message without the azimuth joint, and an
    out-of-order sample are rejected and counted; the estimate is untouched; their
    sample partners are dropped as unmatched; good samples go on."""
    node, feeder = rig({'method': 'kalman_two_position'})
    feed(executor, node, feeder, 30)                                # used to 14.0 s, 14.5 s held
    est = node.estimator
    t, n = est.t, node.samples

    s = feeder.publish_model(tilt=(math.nan, 0.0))                  # t = 15.0
    feeder.publish_model(velocity=(math.inf, 0.0))                  # t = 15.5
    feeder.publish_model(joint='elevation')                         # t = 16.0
    feeder.publish(s.t - 5.0, tilt=(0.0, 0.0), clock=False)          # 10.0: out of order (x3)
    assert spin_until(executor, lambda: node.rejected_samples >= 6, 20.0), dict(node.rejected)
    assert dict(node.rejected) == {'nonfinite': 2, 'malformed': 1, 'out_of_order': 3}
    # only the sample held at 14.5 s was used (the messages stamped after it released it)
    assert est.t == pytest.approx(t + H) and node.samples == n + 1

    feed(executor, node, feeder, 6)                                 # 16.5 ... 19.0
    assert node.unmatched == 3                                      # 15.0, 15.5, 16.0
    assert np.all(np.isfinite(est.x)) and math.isfinite(node.heading)
    # the 1 Hz report at 19 s comes after the sample at 18.5 s at least
    d = wait_diag(executor, feeder, lambda m: int(diag_values(m)['samples']) >= n + 4)
    values = diag_values(d)
    assert values['rejected_samples'] == '6'
    assert values['rejected_nonfinite'] == '2' and values['rejected_out_of_order'] == '3'
    assert values['rejected_malformed'] == '1' and values['unmatched_samples'] == '3'


def test_clock_jump_back_restarts_cleanly(rig, executor):
    """/clock going back (sim/reset, a bag played again) restarts the alignment: estimator
    reset, buffers cleared; samples still in flight from before are rejected; the new run
    aligns from its own first sample."""
    node, feeder = rig({'method': 'kalman_two_position'})
    feed(executor, node, feeder, 60)                                # to 29.5 s (held)
    assert node.restarts == 0 and node.samples == 59
    feeder.publish(30.0, clock=False, topics=('platform/tilt',))     # incomplete when the clock jumps
    assert spin_until(executor, lambda: node.pending == 2, 20.0)

    feeder.model = PlatformModel(PlatformParams())                  # the replay from t = 0
    feeder.pubs['/clock'].publish(Clock(clock=Time().to_msg()))
    assert spin_until(executor, lambda: node.restarts == 1, 20.0), 'no restart on the jump'
    assert node.samples == 0 and node.phase == 'waiting' and node.estimator.t0 is None
    assert node.pending == 0
    d = wait_diag(executor, feeder, lambda m: diag_values(m)['restarts'] == '1')
    assert diag_values(d)['phase'] == 'waiting' and diag_values(d)['samples'] == '0'

    feeder.publish(29.0, clock=False)                                # in flight from before: future
    assert spin_until(executor, lambda: node.rejected['future'] == 3, 20.0), dict(node.rejected)
    feed(executor, node, feeder, 10)
    assert node.samples == 9 and node.estimator.t0 == 0.0
    assert node.estimator.elapsed == pytest.approx(4.0)
    assert node.unmatched == 0 and node.rejected['out_of_order'] == 0


def test_stale_gimbal_is_reported(rig, executor):
    """No gimbal for stale_timeout_s of the other topics' time: ERROR, gimbal named; the
    stream coming back clears it."""
    node, feeder = rig({'method': 'kalman_two_position', 'stale_timeout_s': 2.0})
    feed(executor, node, feeder, 10)
    for _ in range(10):                                             # 5 s without gimbal
        s = feeder.model.sample()
        feeder.publish(s.t, tilt=s.tilt[0], velocity=s.velocity[0],
                       topics=('platform/tilt', 'platform/integrator_velocity'))
        feeder.model.step()
    d = wait_diag(executor, feeder, lambda m: m.status[0].level == DiagnosticStatus.ERROR)
    assert diag_values(d)['stale_topics'] == 'platform/gimbal'
    assert 'platform/gimbal' in d.status[0].message
    assert node.samples == 9                                        # nothing was fed meanwhile
    feed(executor, node, feeder, 6)
    d = wait_diag(executor, feeder, lambda m: diag_values(m)['stale_topics'] == '')
    assert d.status[0].level == DiagnosticStatus.WARN                # aligning
    assert node.unmatched == 10


def test_silence_is_stale_by_wall_clock(rig, executor):
    """Nothing at all arrives (the clock stands still): all three topics go stale after
    stale_wall_timeout_s, reported by the wall-clock timer."""
    node, feeder = rig({'stale_wall_timeout_s': 0.5})
    d = wait_diag(executor, feeder, lambda m: m.status[0].level == DiagnosticStatus.ERROR, 10.0)
    assert diag_values(d)['stale_topics'] == (
        'platform/gimbal, platform/integrator_velocity, platform/tilt')


# ---------------------------------------------------------------------------------- services
def test_restart_service(rig, executor):
    node, feeder = rig({'method': 'double'})
    feed(executor, node, feeder, 20)
    client = feeder.create_client(Trigger, 'alignment/restart')
    assert spin_until(executor, client.service_is_ready, 20.0)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, 20.0)
    assert future.result().success, future.result().message
    assert node.restarts == 1 and node.samples == 0 and node.estimator.t0 is None
    feed(executor, node, feeder, 4)                                  # stamps go on: accepted
    assert node.estimator.t0 == pytest.approx(10.0) and node.rejected_samples == 0
    d = wait_diag(executor, feeder, lambda m: diag_values(m)['restarts'] == '1')
    assert diag_values(d)['method'] == 'double' and diag_values(d)['variant'] == ''


def test_refused_index_is_retried_then_given_up(rig, executor):
    """A refused platform/index is tried index_attempts times, index_retry_s apart; then
    ERROR naming platform/index, and no 'failed' deadline shift."""
    node, feeder = rig({'method': 'kalman_two_position', 'index_time_s': 2.0,
                        'index_retry_s': 1.0, 'index_attempts': 2}, index_ok=False)
    feed(executor, node, feeder, 20)
    assert spin_until(executor, lambda: node.index.given_up, 20.0)
    assert feeder.index_calls == 2
    d = wait_diag(executor, feeder, lambda m: m.status[0].level == DiagnosticStatus.ERROR)
    assert 'platform/index' in d.status[0].message
    assert diag_values(d)['index'].startswith('given up after 2 attempts')



def test_multi_position_schedule_commands_every_turn(rig, executor):
    """index_count turns, each index_period_s after the one before: the node calls
    platform/index for each, the estimator sees each, and each lowers the published sigma."""
    node, feeder = rig({'method': 'kalman_two_position', 'index_time_s': 20.0, 'index_count': 3,
                        'index_period_s': 60.0})
    feed(executor, node, feeder, int(200.0 / H) + 1)
    assert feeder.index_calls == 3 and node.estimator.turns == 3
    assert node.aligned and node.diagnostic_status().level == DiagnosticStatus.OK
    sigma = {seconds(m.header.stamp): math.sqrt(m.orientation_covariance[8]) for m in feeder.headings}
    for turn in (80.0, 140.0):                                  # the later turns, by stamp
        assert sigma[turn + 50.0] < sigma[turn - 0.5], (turn, sigma[turn - 0.5], sigma[turn + 50.0])
    assert diag_values(wait_diag(executor, feeder, lambda m: True))['index'].startswith('commanded')


def test_a_later_turn_refused_after_the_result_is_a_warning(rig, executor):
    """The heading is aligned after the first turn: a platform that refuses the next one
    leaves it valid (WARN naming platform/index), not lost (ERROR)."""
    node, feeder = rig({'method': 'kalman_two_position', 'index_time_s': 20.0, 'index_count': 2,
                        'index_period_s': 60.0, 'index_retry_s': 1.0, 'index_attempts': 2})
    feed(executor, node, feeder, int(75.0 / H))
    assert node.aligned and feeder.index_calls == 1
    feeder.index_ok = False
    feed(executor, node, feeder, int(20.0 / H))
    assert spin_until(executor, lambda: node.index.given_up, 20.0)
    assert feeder.index_calls == 3
    d = wait_diag(executor, feeder, lambda m: 'platform/index' in m.status[0].message)
    assert d.status[0].level == DiagnosticStatus.WARN
    assert node.result == 'aligned'

# ---------------------------------------------------------------------------------- parameters
@pytest.mark.parametrize('name,value', [('latitude_deg', 89.0), ('method', 'unknown'),
                                        ('kalman_variant', 'other'), ('stale_timeout_s', 0.0),
                                        ('latitude_deg', 45)])
def test_bad_parameters_refused_at_start(ros_context, name, value):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        AlignmentNode(context=ros_context, parameter_overrides=[Parameter(name, value=value)])


def test_bad_parameters_refused_at_runtime(rig):
    node, _ = rig()
    for name, value in (('latitude_deg', 89.0), ('aligned_sigma_deg', 0.0), ('stale_timeout_s', -1.0)):
        (result,) = node.set_parameters([Parameter(name, value=value)])
        assert not result.successful and name in result.reason
    (result,) = node.set_parameters([Parameter('method', value='double')])
    assert not result.successful                                   # read-only
    (result,) = node.set_parameters([Parameter('latitude_deg', value=45.0)])
    assert result.successful and node.params.latitude_deg == 60.0   # at the next restart
    node.restart('test')
    assert node.params.latitude_deg == 45.0


def test_bad_start_parameter_is_one_error_line_and_exit_1():
    proc = subprocess.run(
        [sys.executable, '-m', 'gyrocompass_ros.nodes.alignment', '--ros-args', '-p', 'method:=foo'],
        capture_output=True, text=True, timeout=30, cwd=REPO)
    assert proc.returncode == 1
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "'method'" in lines[0] and 'Traceback' not in proc.stderr, proc.stderr
