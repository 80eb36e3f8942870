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
