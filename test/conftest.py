"""Shared pytest fixtures.

ROS tests get a private rclpy Context bound to a private ROS_DOMAIN_ID and
localhost-only discovery (DESIGN.md §5): nodes and executors are created on that
context, and everything is torn down when the test ends.  Waiting is done with
`spin_until`, which spins an executor until a predicate holds or a deadline passes,
never with sleeps.
"""
import os
import time
import uuid

import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('RCUTILS_LOGGING_MIN_SEVERITY', 'WARN')

# Domain ids 0..101 are valid with localhost discovery; spread per worker process so
# concurrent pytest runs on one machine (developers, CI) do not see each other.
_DOMAIN_BASE = int(os.environ.get('GC_TEST_DOMAIN_BASE', str(40 + os.getpid() % 50)))
_domain_counter = [0]


def next_domain_id():
    _domain_counter[0] += 1
    return _DOMAIN_BASE + (_domain_counter[0] % 12)


@pytest.fixture
def ros_context():
    """A fresh rclpy Context on a private domain; shut down after the test."""
    rclpy = pytest.importorskip('rclpy')
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    try:
        yield ctx
    finally:
        if ctx.ok():
            rclpy.shutdown(context=ctx)


@pytest.fixture
def executor(ros_context):
    """A SingleThreadedExecutor bound to `ros_context`; its nodes are destroyed after."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    try:
        yield ex
    finally:
        for node in list(ex.get_nodes()):
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()


def spin_until(executor, predicate, timeout_s, step_s=0.01):
    """Spin `executor` until `predicate()` is true; return it (False on deadline)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=step_s)
    return True


class MatchedCount:
    """A ``matched`` event callback: ``count`` is how many peers DDS has matched.

    A peer appears in the graph (``get_subscription_count``) before DDS has matched it,
    and what is published in between is lost; wait on ``count`` instead.
    """

    def __init__(self):
        self.count = 0

    def __call__(self, info):
        self.count = info.current_count


def create_matched_publisher(node, msg_type, topic, qos):
    """Create a publisher and return ``(publisher, MatchedCount)``."""
    from rclpy.event_handler import PublisherEventCallbacks

    matched = MatchedCount()
    pub = node.create_publisher(msg_type, topic, qos,
                                event_callbacks=PublisherEventCallbacks(matched=matched))
    return pub, matched


@pytest.fixture
def private_ns():
    """Node keyword arguments for a namespace of the test's own.

    Concurrent test runs can share a domain id; a namespace per test keeps their
    traffic apart.  The contract's absolute topics (``/clock``, ``/diagnostics``) are
    remapped into the namespace too.
    """
    ns = f'/test_{uuid.uuid4().hex[:12]}'
    return dict(namespace=ns, cli_args=['--ros-args', '-r', f'/clock:={ns}/clock',
                                        '-r', f'/diagnostics:={ns}/diagnostics'])


# ---------------------------------------------------------------------------- the node tests' rig
try:
    from rclpy.node import Node as _Node
except ImportError:             # no ROS: the tests that use these skip (pytest.importorskip)
    _Node = object


def simulator_topics() -> dict:
    """The simulator's topics and their message types; integrator_velocity last: the
    simulator waits for it, so the others are matched first."""
    from geometry_msgs.msg import Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    return {
        '/clock': Clock,
        'platform/tilt': Vector3Stamped,
        'platform/gimbal': JointState,
        'sim/truth/heading': Imu,
        'sim/truth/gyro_drift': Vector3Stamped,
        'platform/integrator_velocity': Vector3Stamped,
    }


def seconds(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def q_heading(msg) -> float:
    """True heading [rad] of an Imu's orientation."""
    from gyrocompass_ros.core.rep103 import quaternion_to_heading

    q = msg.orientation
    return float(quaternion_to_heading((q.x, q.y, q.z, q.w)))


def diag_values(msg) -> dict:
    (status,) = [s for s in msg.status if s.name == 'alignment']
    return {kv.key: kv.value for kv in status.values}


class Feeder(_Node):
    """Plays the platform for the alignment node: /clock, tilt, velocity, gimbal;
    platform/index; keeps every heading, heading_deg, drift and diagnostics message."""

    def __init__(self, context, where, index_ok=True, **physics):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import Float64
        from std_srvs.srv import Trigger

        from gyrocompass_ros.core.params import PlatformParams
        from gyrocompass_ros.core.platform import PlatformModel
        from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos

        super().__init__('feeder', context=context, **where)
        self.model = PlatformModel(PlatformParams(**physics))
        self.sent = 0                               # sensor messages published
        self.index_ok = index_ok
        self.index_calls = 0
        qos = sensor_qos()
        self.pubs = {}
        self.matched = []
        for topic, kind in (('/clock', Clock), ('platform/tilt', Vector3Stamped),
                            ('platform/integrator_velocity', Vector3Stamped),
                            ('platform/gimbal', JointState)):
            self.pubs[topic], matched = create_matched_publisher(self, kind, topic, qos)
            self.matched.append(matched)
        self.create_service(Trigger, 'platform/index', self._on_index)
        self.headings, self.degrees, self.drifts, self.diags = [], [], [], []
        latched = heading_qos()
        deep = QoSProfile(depth=5000, reliability=latched.reliability, durability=latched.durability)
        self.create_subscription(Imu, 'alignment/heading', self.headings.append, deep)
        self.create_subscription(Float64, 'alignment/heading_deg',
                                 lambda m: self.degrees.append(m.data), deep)
        self.create_subscription(Vector3Stamped, 'alignment/gyro_drift', self.drifts.append, 100)
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 100)

    def _on_index(self, request, response):
        self.index_calls += 1
        response.success = self.index_ok
        if self.index_ok:
            self.model.command_index()
            response.message = 'turning'
        else:
            response.message = 'refused by the test'
        return response

    def publish(self, t, tilt=(0.0, 0.0), velocity=(0.0, 0.0), gimbal=(0.0, 0.0), clock=True,
                topics=('platform/tilt', 'platform/integrator_velocity', 'platform/gimbal'),
                joint='azimuth', gimbal_frame=''):
        """Publish one sample stamped ``t`` (/clock first), only on ``topics``."""
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.time import Time
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        stamp = Time(nanoseconds=round(t * 1e9)).to_msg()
        if clock:
            self.pubs['/clock'].publish(Clock(clock=stamp))
        for topic, (x, y) in (('platform/tilt', tilt), ('platform/integrator_velocity', velocity)):
            if topic in topics:
                msg = Vector3Stamped()
                msg.header.stamp = stamp
                msg.header.frame_id = 'platform'
                msg.vector.x, msg.vector.y = float(x), float(y)
                self.pubs[topic].publish(msg)
                self.sent += 1
        if 'platform/gimbal' in topics:
            msg = JointState(name=[joint], position=[float(gimbal[0])], velocity=[float(gimbal[1])])
            msg.header.stamp, msg.header.frame_id = stamp, gimbal_frame
            self.pubs['platform/gimbal'].publish(msg)
            self.sent += 1

    def publish_model(self, **kwargs):
        """Publish the model's current sample (``kwargs`` override parts), then step it."""
        s = self.model.sample()
        values = dict(tilt=s.tilt[0], velocity=s.velocity[0],
                      gimbal=(s.gimbal_angle[0], s.gimbal_rate[0]))
        values.update(kwargs)
        self.publish(s.t, **values)
        self.model.step()
        return s


@pytest.fixture
def rig(ros_context, executor, private_ns):
    """rig(node_overrides, **physics) -> (alignment node, feeder), matched and spinning."""
    from rclpy.parameter import Parameter

    from gyrocompass_ros.nodes.alignment import AlignmentNode

    def make(overrides=None, index_ok=True, **physics):
        # hold_wall_s: a held sample is used when the next comes, however slow the test
        params = dict(use_sim_time=True, stale_wall_timeout_s=120.0, hold_wall_s=60.0)
        params.update(overrides or {})
        feeder = Feeder(ros_context, private_ns, index_ok=index_ok, **physics)
        node = AlignmentNode(context=ros_context, **private_ns, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        executor.add_node(feeder)
        executor.add_node(node)
        assert spin_until(executor, lambda: all(m.count >= 1 for m in feeder.matched), 10.0), \
            'the node did not match the feeder'
        return node, feeder
    return make


def taken(executor, node, feeder, timeout_s: float = 20.0) -> bool:
    """Spin until the node has taken every sensor message the feeder sent (used, held by
    the input gate until every topic moves past its stamp, or rejected)."""
    return spin_until(executor, lambda: sum(node.received.values()) >= feeder.sent, timeout_s)


def feed(executor, node, feeder, n, **kwargs):
    """Publish ``n`` model samples, each once the node has taken the previous one; return
    the last.  (The node uses a sample when the next one arrives.)"""
    for _ in range(n):
        s = feeder.publish_model(**kwargs)
        assert taken(executor, node, feeder), 'sample not taken'
    return s


def wait_diag(executor, feeder, predicate, timeout_s=5.0):
    """Spin until a diagnostics message (the latest) satisfies ``predicate``; return it."""
    def ok():
        return feeder.diags and predicate(feeder.diags[-1])
    assert spin_until(executor, ok, timeout_s), \
        f'no such diagnostics; last: {diag_values(feeder.diags[-1]) if feeder.diags else None}'
    return feeder.diags[-1]
