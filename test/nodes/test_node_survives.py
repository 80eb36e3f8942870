"""Messages that used to end a node through an rclpy call (issue 18), over real DDS.

* A ``/clock`` message with a negative time: rclpy's time source raises ``ValueError``
  from ``Time.from_msg`` inside its ``/clock`` callback, which leaves the executor and ends
  every node on sim time.  :func:`~gyrocompass_ros.nodes.lifecycle.guard_clock` refuses it
  with a warning; the clock keeps its last time.
* A sensor sample stamped before 1970: the alignment node built the heading's stamp with
  ``rclpy.time.Time(nanoseconds=...)``, which refuses a negative value.

Each test first shows the failure the guard prevents where it can (an unguarded node), so
it asserts something that could fail.
"""
import pytest

from conftest import create_matched_publisher, spin_until, taken

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time as TimeMsg  # noqa: E402
from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from gyrocompass_ros.nodes.qos import sensor_qos  # noqa: E402
from gyrocompass_ros.nodes.recorder import Recorder  # noqa: E402
from gyrocompass_ros.nodes.lifecycle import guard_clock  # noqa: E402

pytestmark = pytest.mark.ros


class ClockSource(Node):
    def __init__(self, context, where):
        super().__init__('clock_source', context=context, **where)
        self.pub, self.matched = create_matched_publisher(self, Clock, '/clock', sensor_qos())

    def send(self, sec, nanosec=0):
        self.pub.publish(Clock(clock=TimeMsg(sec=sec, nanosec=nanosec)))


def sim_time_node(context, where, name='sim_time_node'):
    return Node(name, context=context, **where,
                parameter_overrides=[Parameter('use_sim_time', value=True)])


def test_unguarded_node_dies_of_a_negative_clock(ros_context, executor, private_ns):
    """What the guard is for: rclpy alone lets the ValueError out of spin_once."""
    node = sim_time_node(ros_context, private_ns)
    source = ClockSource(ros_context, private_ns)
    executor.add_node(node)
    executor.add_node(source)
    assert spin_until(executor, lambda: source.matched.count >= 1, 10.0)
    source.send(-1)
    with pytest.raises(ValueError, match='negative'):
        spin_until(executor, lambda: False, 5.0)


def test_guarded_clock_refuses_a_negative_time_and_keeps_the_last(ros_context, executor,
                                                                   private_ns):
    node = sim_time_node(ros_context, private_ns)
    guard = guard_clock(node)
    assert guard_clock(node) is guard                  # idempotent
    source = ClockSource(ros_context, private_ns)
    executor.add_node(node)
    executor.add_node(source)
    assert spin_until(executor, lambda: source.matched.count >= 1, 10.0)
    now = lambda: node.get_clock().now().nanoseconds  # noqa: E731
    source.send(42)
    assert spin_until(executor, lambda: now() == 42_000_000_000, 10.0)
    for n in (1, 2):          # the /clock subscription keeps one message: take each one
        source.send(-5, 7)
        assert spin_until(executor, lambda: guard.refused == n, 10.0)
        assert now() == 42_000_000_000
    source.send(43)
    assert spin_until(executor, lambda: now() == 43_000_000_000, 10.0)


def test_guard_applies_to_a_subscription_made_later(ros_context, executor, private_ns):
    """use_sim_time set at runtime: the time source subscribes to /clock then."""
    node = Node('late_sim_time', context=ros_context, **private_ns)
    guard = guard_clock(node)
    node.set_parameters([Parameter('use_sim_time', value=True)])
    source = ClockSource(ros_context, private_ns)
    executor.add_node(node)
    executor.add_node(source)
    assert spin_until(executor, lambda: source.matched.count >= 1, 10.0)
    source.send(-3)
    assert spin_until(executor, lambda: guard.refused == 1, 10.0)
    source.send(7)
    assert spin_until(executor, lambda: node.get_clock().now().nanoseconds == 7_000_000_000, 10.0)


def test_alignment_and_recorder_on_sim_time_survive_a_negative_clock(rig, ros_context, executor,
                                                                       private_ns, tmp_path):
    node, feeder = rig({'method': 'kalman_two_position'})
    recorder = Recorder(context=ros_context, **private_ns, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('output_dir', value=str(tmp_path / 'bag')),
        Parameter('topics', value=['/clock'])])
    executor.add_node(recorder)
    assert spin_until(executor, lambda: recorder.recorded_topics, 10.0)
    feeder.pubs['/clock'].publish(Clock(clock=TimeMsg(sec=-1)))
    assert spin_until(executor, lambda: node.clock_guard.refused == 1
                      and recorder.clock_guard.refused == 1, 10.0)
    for _ in range(4):
        feeder.publish_model()
        assert taken(executor, node, feeder)
    assert node.get_clock().now().nanoseconds == 1_500_000_000
    assert spin_until(executor, lambda: recorder.message_count >= 5, 10.0)
    recorder.close()


def test_alignment_survives_a_sample_stamped_before_1970(rig, executor):
    """The gate lets a negative stamp through (it is in order); the heading published
    with it carries it unchanged instead of raising in rclpy's Time."""
    node, feeder = rig({'method': 'kalman_two_position'})
    # -9.5 s, and -9.0 s which releases it (a sample is used once every topic moves on)
    for stamp in (TimeMsg(sec=-10, nanosec=500_000_000), TimeMsg(sec=-9)):
        for topic in ('platform/tilt', 'platform/integrator_velocity'):
            msg = Vector3Stamped()
            msg.header.stamp, msg.header.frame_id = stamp, 'platform'
            feeder.pubs[topic].publish(msg)
        msg = JointState(name=['azimuth'], position=[0.0], velocity=[0.0])
        msg.header.stamp = stamp
        feeder.pubs['platform/gimbal'].publish(msg)
    assert spin_until(executor, lambda: node.samples == 1, 20.0)
    assert spin_until(executor, lambda: feeder.drifts, 10.0)
    got = feeder.drifts[-1].header.stamp
    assert (got.sec, got.nanosec) == (-10, 500_000_000)
