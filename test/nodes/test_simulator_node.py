"""The platform_simulator node over real DDS: topics, stamps, loss, services, parameters."""
import math
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from conftest import simulator_topics, spin_until

rclpy = pytest.importorskip('rclpy')

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from gyrocompass_ros.core.params import PlatformParams  # noqa: E402
from gyrocompass_ros.core.rep103 import quaternion_to_heading  # noqa: E402
from gyrocompass_ros.core.schema import ParameterError, load_yaml  # noqa: E402
from gyrocompass_ros.core.units import ARCMIN, DEG, DEG_PER_H  # noqa: E402
from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator, SimulatorNodeParams  # noqa: E402
from gyrocompass_ros.nodes.qos import sensor_qos  # noqa: E402

pytestmark = pytest.mark.ros
REPO = Path(__file__).resolve().parents[2]

MSG_TYPES = simulator_topics()


def isolated():
    """Node keyword arguments for a private namespace, /clock included.

    Concurrent test runs can share a domain id; a namespace per test keeps their
    topics, services and parameter services apart.
    """
    ns = f'/test_{uuid.uuid4().hex[:12]}'
    return dict(namespace=ns, cli_args=['--ros-args', '-r', f'/clock:={ns}/clock'])


def seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


class Collector(Node):
    """Keeps every message of every simulator topic."""

    def __init__(self, context, **kwargs):
        super().__init__('collector', context=context, **kwargs)
        self.msgs = {topic: [] for topic in MSG_TYPES}
        for topic, kind in MSG_TYPES.items():
            self.create_subscription(kind, topic, self.msgs[topic].append, sensor_qos())

    def stamps(self, topic):
        get = (lambda m: m.clock) if topic == '/clock' else (lambda m: m.header.stamp)
        return np.array([seconds(get(m)) for m in self.msgs[topic]])

    def last_t(self):
        vel = self.msgs['platform/integrator_velocity']
        return seconds(vel[-1].header.stamp) if vel else -1.0

    def clear(self):
        for msgs in self.msgs.values():
            msgs.clear()


@pytest.fixture
def start(ros_context, executor):
    """start(**overrides) -> (simulator, collector), both spinning in `executor`."""
    def make(**overrides):
        where = isolated()
        collector = Collector(ros_context, **where)
        overrides.setdefault('wait_for_subscribers', 1)
        sim = PlatformSimulator(context=ros_context, **where, parameter_overrides=[
            Parameter(k, value=v) for k, v in overrides.items()])
        executor.add_node(collector)
        executor.add_node(sim)
        return sim, collector
    return make


def received_all(sim, collector):
    return sim.finished and all(len(collector.msgs[t]) >= n for t, n in sim.published.items())


def call(executor, node, srv_type, name, timeout_s=5.0):
    client = node.create_client(srv_type, name)
    assert spin_until(executor, client.service_is_ready, timeout_s), f'{name} not available'
    future = client.call_async(srv_type.Request())
    assert spin_until(executor, future.done, timeout_s), f'{name} did not answer'
    return future.result()


def test_full_paper_run_at_large_factor_loses_nothing(start, executor):
    """15 min of the paper case as fast as the CPU goes: every sample of every topic arrives,
    stamps strictly increase by h, match /clock, and carry the documented content."""
    sim, col = start(real_time_factor=1000.0, duration_s=900.0)
    assert spin_until(executor, lambda: received_all(sim, col), 30.0)

    clock = col.stamps('/clock')
    np.testing.assert_allclose(clock, np.arange(1801) * 0.5, atol=1e-9)
    for topic in MSG_TYPES:
        assert sim.published[topic] == 1801
        assert len(col.msgs[topic]) == 1801, f'{topic} lost messages'
        stamps = col.stamps(topic)
        assert np.all(np.diff(stamps) > 0), f'{topic} stamps not strictly increasing'
        np.testing.assert_array_equal(stamps, clock)

    tilt0 = col.msgs['platform/tilt'][0]
    assert tilt0.header.frame_id == 'platform'
    assert tilt0.vector.x == pytest.approx(2 * DEG, abs=1e-4)        # paper: 2 deg initial tilt
    assert col.msgs['platform/integrator_velocity'][0].header.frame_id == 'platform'
    gimbal = col.msgs['platform/gimbal'][-1]
    assert list(gimbal.name) == ['azimuth'] and len(gimbal.position) == len(gimbal.velocity) == 1

    imu = col.msgs['sim/truth/heading'][0]
    assert imu.header.frame_id == 'base_link'
    q = imu.orientation
    yaw = math.pi / 2 - 30 * DEG                                     # swing is 0 at t = 0
    assert (q.x, q.y, q.z, q.w) == pytest.approx((0, 0, math.sin(yaw / 2), math.cos(yaw / 2)))
    assert imu.angular_velocity_covariance[0] == -1 and imu.linear_acceleration_covariance[0] == -1
    assert 0 < imu.orientation_covariance[8] < 1e-6
    headings = np.degrees([quaternion_to_heading((m.orientation.x, m.orientation.y,
                                                   m.orientation.z, m.orientation.w))
                           for m in col.msgs['sim/truth/heading']])
    assert headings.min() == pytest.approx(29.0, abs=0.01)            # 1 deg swing
    assert headings.max() == pytest.approx(31.0, abs=0.01)

    drift = np.array([[m.vector.x, m.vector.y, m.vector.z] for m in col.msgs['sim/truth/gyro_drift']])
    np.testing.assert_allclose(drift.mean(axis=0) / DEG_PER_H, [3.0, 3.0, 0.3], atol=0.02)


def test_index_turns_gimbal_180_at_slew_rate(start, executor):
    """platform/index turns the reading by 180 deg (within the indexing error bound and
    noise) in 180/slew s; a second command while turning is refused with a reason."""
    # at 100x the call is served long before the run ends, whatever else the machine does
    sim, col = start(real_time_factor=100.0, duration_s=120.0, swing_amplitude_deg=0.0)
    assert spin_until(executor, lambda: col.last_t() >= 10.0, 10.0)
    reply = call(executor, col, Trigger, 'platform/index')
    assert reply.success, reply.message
    again = call(executor, col, Trigger, 'platform/index')
    assert not again.success and 'turning' in again.message
    assert spin_until(executor, lambda: received_all(sim, col), 10.0)

    t = col.stamps('platform/gimbal')
    angle = np.array([m.position[0] for m in col.msgs['platform/gimbal']])
    rate = np.array([m.velocity[0] for m in col.msgs['platform/gimbal']])
    # at rest the hold loop moves the platform too (by the reading's noise over tau): a turn
    # is the slew rate
    turning = np.abs(rate) > 5.0 * DEG
    moving = t[turning]
    assert moving[0] >= 10.0
    assert moving[-1] - moving[0] == pytest.approx(180.0 / 10.0, abs=0.5 + 1e-9)
    bound = 3.5 * ARCMIN + 4 * 0.1 * ARCMIN                       # indexing error + 4 sigma noise
    np.testing.assert_allclose(rate[turning], 10.0 * DEG, atol=bound / 18.0)
    before = angle[t < moving[0]].mean()
    after = angle[t > moving[-1] + 0.5].mean()
    assert abs((after - before) - math.pi) <= bound


def test_reset_restarts_at_zero_and_applies_new_parameters(start, executor):
    """sim/reset restarts time at 0 and replays the seeded run; physics set while running
    take effect only at the reset."""
    sim, col = start(real_time_factor=100.0)
    assert spin_until(executor, lambda: col.last_t() >= 20.0, 10.0)
    first = {seconds(m.header.stamp): m.vector.x for m in col.msgs['platform/integrator_velocity']}

    col.clear()                      # samples still in flight before the reset stay older

    def replayed():
        stamps = col.stamps('platform/integrator_velocity')
        starts = np.flatnonzero(stamps == 0.0)
        return stamps[starts[0]:] if len(starts) else stamps[:0]

    assert call(executor, col, Trigger, 'sim/reset').success
    assert spin_until(executor, lambda: replayed().size and replayed()[-1] >= 20.0, 10.0)
    assert np.all(np.diff(replayed()) > 0)
    vel = col.msgs['platform/integrator_velocity'][-len(replayed()):]
    replay = {seconds(m.header.stamp): m.vector.x for m in vel}
    common = sorted(set(first) & set(replay))
    assert common[0] == 0.0 and len(common) >= 40
    assert [first[t] for t in common] == [replay[t] for t in common]

    params = AsyncParameterClient(col, 'platform_simulator')
    assert spin_until(executor, params.services_are_ready, 20.0)
    future = params.set_parameters([Parameter('latitude_deg', value=45.0)])
    assert spin_until(executor, future.done, 20.0) and future.result().results[0].successful
    assert sim.model.runs[0].latitude_deg == 60.0
    assert call(executor, col, Trigger, 'sim/reset').success
    # at 100x one 10 ms tick is 1 s of simulation: the reply may arrive a tick later
    assert sim.model.runs[0].latitude_deg == 45.0 and sim.t <= 10.0


BAD = [('latitude_deg', 89.0), ('latitude_deg', 95.0), ('step_s', 0.0), ('k_u', -1.0),
       ('random_drift_sigma_deg_h', -0.01), ('real_time_factor', 0.0), ('latitude_deg', 45)]


def test_bad_parameters_refused_at_runtime(start, executor):
    """Remote set_parameters refuses bad values with a reason naming the parameter and
    leaves the value unchanged; good values are accepted and a new factor applies at once."""
    sim, col = start(real_time_factor=1.0, wait_for_subscribers=0)
    client = AsyncParameterClient(col, 'platform_simulator')
    assert spin_until(executor, client.services_are_ready, 20.0)

    def set_one(name, value):
        future = client.set_parameters([Parameter(name, value=value)])
        assert spin_until(executor, future.done, 20.0)
        return future.result().results[0]

    for name, value in BAD:
        result = set_one(name, value)
        assert not result.successful, (name, value)
        if not isinstance(value, int):          # rclpy's type refusal does not name it
            assert name in result.reason, result.reason
        assert sim.get_parameter(name).value == getattr(
            PlatformParams() if name in PlatformParams.field_map() else SimulatorNodeParams(), name)
    assert set_one('k_u', 100.0).successful
    assert set_one('real_time_factor', 400.0).successful
    assert spin_until(executor, lambda: sim.t >= 50.0, 10.0)     # 50 s at 1x would time out


@pytest.mark.parametrize('name,value', BAD)
def test_bad_parameters_refused_at_start(ros_context, name, value):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        PlatformSimulator(context=ros_context, parameter_overrides=[Parameter(name, value=value)])


def test_bad_start_parameter_is_one_error_line_and_exit_1():
    proc = subprocess.run(
        [sys.executable, '-m', 'gyrocompass_ros.nodes.platform_simulator',
         '--ros-args', '-p', 'latitude_deg:=95.0'],
        capture_output=True, text=True, timeout=30, cwd=REPO)
    assert proc.returncode == 1
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and 'latitude_deg' in lines[0] and 'Traceback' not in proc.stderr, \
        proc.stderr


def test_descriptors_carry_unit_range_and_mutability(ros_context):
    sim = PlatformSimulator(context=ros_context)
    lat = sim.describe_parameter('latitude_deg')
    assert '[deg]' in lat.description and lat.floating_point_range[0].to_value == 89.0
    assert '< 89.0' in lat.additional_constraints
    assert sim.describe_parameter('step_s').read_only
    assert not sim.describe_parameter('real_time_factor').read_only
    assert '>= 0.001' in sim.describe_parameter('real_time_factor').additional_constraints
    sim.destroy_node()


def test_paper_yaml_is_the_schema_defaults(ros_context):
    """config/paper.yaml through the ROS params-file parser gives the paper case, and
    config/default.yaml is valid for the simulator."""
    sim = PlatformSimulator(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(REPO / 'config' / 'paper.yaml')])
    assert sim.physics == PlatformParams()
    sim.destroy_node()
    default = load_yaml(REPO / 'config' / 'default.yaml', 'platform_simulator')
    assert PlatformParams.from_mapping(default, unknown='ignore').latitude_deg == 45.0
    assert SimulatorNodeParams.from_mapping(default, unknown='ignore').real_time_factor == 1.0
