"""wait_for_subscribers holds the simulator until every subscription on every topic is
matched (issue 10): a node that subscribes to the velocity topic first and to the others
a moment later (as the recorder does, one topic at a time) still gets t = 0 on each.
Before, the simulator started as soon as the velocity topic matched, and a recorder
joining over a lossy link lost whole topics (/clock 2 of 401)."""
import os
import subprocess
import sys
import uuid

import pytest

from conftest import simulator_topics, spin_until

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: E402
from rclpy.node import Node  # noqa: E402

from gyrocompass_ros.nodes.qos import sensor_qos  # noqa: E402

MSG_TYPES = simulator_topics()


def test_simulator_waits_for_every_topic_of_a_subscriber(ros_context, executor):
    ns = f'/test_{uuid.uuid4().hex[:12]}'
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()))
    sim = subprocess.Popen(
        [sys.executable, '-m', 'gyrocompass_ros.nodes.platform_simulator', '--ros-args',
         '-r', f'__ns:={ns}', '-r', f'/clock:={ns}/clock', '-p', 'real_time_factor:=100.0',
         '-p', 'duration_s:=5.0', '-p', 'wait_for_subscribers:=1', '-p', 'wait_settle_s:=1.0'],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        node = Node('late_topics', context=ros_context, namespace=ns,
                    cli_args=['--ros-args', '-r', f'/clock:={ns}/clock'])
        executor.add_node(node)
        first = {}
        matched = []
        node.create_subscription(
            MSG_TYPES['platform/integrator_velocity'], 'platform/integrator_velocity',
            lambda m: first.setdefault('platform/integrator_velocity', m), sensor_qos(),
            event_callbacks=SubscriptionEventCallbacks(matched=lambda i: matched.append(i)))
        assert spin_until(executor, lambda: matched, 20.0), 'velocity never matched'
        for topic, kind in MSG_TYPES.items():       # the rest, after the velocity matched
            if topic != 'platform/integrator_velocity':
                node.create_subscription(kind, topic, lambda m, t=topic: first.setdefault(t, m),
                                         sensor_qos())
        assert spin_until(executor, lambda: len(first) == len(MSG_TYPES), 30.0), sorted(first)
    finally:
        sim.terminate()
        _, err = sim.communicate(timeout=20)
    for topic, msg in first.items():
        stamp = msg.clock if topic == '/clock' else msg.header.stamp
        assert (stamp.sec, stamp.nanosec) == (0, 0), f'{topic} started at {stamp}'
    assert sim.returncode == 0 and 'Traceback' not in err, err
