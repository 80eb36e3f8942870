"""The recorder as a process: SIGINT/SIGTERM finalise the bag, SIGKILL leaves a recoverable one."""
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import create_matched_publisher, spin_until

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from gyrocompass_ros.bag import BagError, BagReader, recover_bag  # noqa: E402

pytestmark = pytest.mark.ros
TOPIC = 'platform/tilt'
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def start_recorder(ros_context, private_ns, out):
    """The recorder process, in the test's domain and namespace."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()))
    return subprocess.Popen(
        [sys.executable, '-m', 'gyrocompass_ros.nodes.recorder', '--ros-args',
         '-r', f"__ns:={private_ns['namespace']}",
         '-p', f'output_dir:={out}', '-p', f'topics:=[{TOPIC}]'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def tilt(i):
    msg = Vector3Stamped()
    msg.header.stamp.sec = i
    msg.vector.x = float(i)
    return msg


@pytest.fixture
def publisher(ros_context, executor, private_ns):
    node = Node('tilt_source', context=ros_context, **private_ns)
    executor.add_node(node)
    return create_matched_publisher(node, Vector3Stamped, TOPIC, QOS)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_signal_finalises_the_bag(ros_context, executor, private_ns, publisher, tmp_path,
                                  signum):
    pub, matched = publisher
    proc = start_recorder(ros_context, private_ns, tmp_path / 'bag')
    try:
        assert spin_until(executor, lambda: matched.count >= 1, 20), 'recorder never matched'
        for i in range(500):
            pub.publish(tilt(i))
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        proc.send_signal(signum)
        output, _ = proc.communicate(timeout=15)
    finally:
        proc.kill()
    assert proc.returncode == 0, output
    assert 'closed, 500 messages' in output, output
    with BagReader(tmp_path / 'bag') as bag:
        assert [m.vector.x for *_, m in bag.decoded_messages()] == [float(i) for i in range(500)]


def test_sigkill_leaves_a_recoverable_prefix(ros_context, executor, private_ns, publisher,
                                            tmp_path):
    pub, matched = publisher
    proc = start_recorder(ros_context, private_ns, tmp_path / 'bag')
    try:
        assert spin_until(executor, lambda: matched.count >= 1, 20), 'recorder never matched'
        # 200 msg/s for 2.5 s; remember how many were out 1 s before the kill.
        start = time.monotonic()
        sent, sent_1s_before = 0, 0
        while (elapsed := time.monotonic() - start) < 2.5:
            while sent < elapsed * 200:
                pub.publish(tilt(sent))
                sent += 1
            if elapsed <= 1.5:
                sent_1s_before = sent
            executor.spin_once(timeout_sec=0.002)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=15)
    finally:
        proc.kill()
    assert not (tmp_path / 'bag' / 'metadata.yaml').exists()
    with pytest.raises(BagError, match='not finalised'):
        BagReader(tmp_path / 'bag')
    report = recover_bag(tmp_path / 'bag')
    assert sent_1s_before <= report.message_count <= sent, \
        f'sent {sent}, {sent_1s_before} 1 s before the kill, recovered {report.message_count}'
    with BagReader(report.output) as bag:
        values = [m.vector.x for *_, m in bag.decoded_messages()]
    assert values == [float(i) for i in range(report.message_count)]


def test_refuses_an_existing_output_dir_in_one_line(ros_context, private_ns, tmp_path):
    (tmp_path / 'bag').mkdir()
    proc = start_recorder(ros_context, private_ns, tmp_path / 'bag')
    output, _ = proc.communicate(timeout=30)
    assert proc.returncode == 1
    [line] = output.strip().splitlines()
    assert 'exists already; not overwriting' in line
    assert list((tmp_path / 'bag').iterdir()) == []
