"""``gyrocompass_demo``: the paper's 15-min headline case over real DDS, in one process.

Stages, one function each, so more nodes (the alignment node) can join the same
executor:

1. :func:`make_context` - an rclpy Context with localhost-only discovery;
2. :func:`start_simulator` - the ``platform_simulator`` node at a large real-time
   factor, holding at t = 0 until the monitor has subscribed;
3. :class:`PlatformMonitor` - subscribes to every simulator topic, counts what
   arrives, and indexes the platform through ``platform/index`` at ``index_at_s``;
4. :func:`run` - spins the executor until the simulator finished and everything
   published has arrived (or a deadline);
5. :func:`single_gyrocompass_table` / :func:`print_report` - the table every
   ``every_s`` of simulation time and the message/real-time-factor summary.

The heading in the table is single gyrocompassing, chi = atan2(Vy, Vx) for the
platform y axis, minus the gimbal angle for the vehicle; with the paper's 3 deg/h
drifts it is tens of degrees off (DESIGN.md §1), which is the point of indexing.
"""
from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass, field

import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import get_rmw_implementation_identifier
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from gyrocompass_ros.core.params import ARCMIN, ParameterError
from gyrocompass_ros.core.platform import wrap_pi
from gyrocompass_ros.core.rep103 import quaternion_to_heading
from gyrocompass_ros.nodes.platform_simulator import TOPICS, PlatformSimulator, sensor_qos


@dataclass
class DemoOptions:
    """What the demo runs; the defaults are the paper's headline case."""
    real_time_factor: float = 200.0
    duration_s: float = 900.0
    index_at_s: float = 450.0
    every_s: float = 60.0
    params_file: str | None = None
    domain_id: int | None = None


def make_context(domain_id: int | None = None) -> Context:
    """An initialised rclpy Context restricted to this machine."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    return context


def start_simulator(context: Context, options: DemoOptions,
                    subscribers: int = 1) -> PlatformSimulator:
    """The simulator node; it waits for ``subscribers`` monitors before stepping."""
    cli_args = ['--ros-args', '--params-file', options.params_file] if options.params_file else None
    return PlatformSimulator(context=context, cli_args=cli_args, parameter_overrides=[
        Parameter('real_time_factor', value=float(options.real_time_factor)),
        Parameter('duration_s', value=float(options.duration_s)),
        Parameter('wait_for_subscribers', value=subscribers),
    ])


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


@dataclass
class Record:
    """What the monitor keeps of one topic: the received stamps and values by stamp."""
    stamps: list[float] = field(default_factory=list)
    values: dict[float, tuple] = field(default_factory=dict)

    def add(self, t: float, *value) -> None:
        self.stamps.append(t)
        self.values[t] = value


class PlatformMonitor(Node):
    """Subscribes to every simulator topic and indexes the platform once at ``index_at_s``."""

    def __init__(self, context: Context, index_at_s: float, depth: int):
        super().__init__('platform_monitor', context=context)
        self.records = {topic: Record() for topic in TOPICS}
        self.index_at_s = index_at_s
        self.index_reply: str | None = None
        self._index_future = None
        self._index_client = self.create_client(Trigger, 'platform/index')
        qos = sensor_qos(depth)
        self.create_subscription(ClockMsg, '/clock',
                                 lambda m: self.records['/clock'].add(_seconds(m.clock)), qos)
        self.create_subscription(Vector3Stamped, 'platform/tilt',
                                 lambda m: self._store_vector('platform/tilt', m), qos)
        self.create_subscription(JointState, 'platform/gimbal', self._on_gimbal, qos)
        self.create_subscription(Imu, 'sim/truth/heading', self._on_heading, qos)
        self.create_subscription(Vector3Stamped, 'sim/truth/gyro_drift',
                                 lambda m: self._store_vector('sim/truth/gyro_drift', m), qos)
        # last, so the simulator (waiting for this one) starts with all topics matched
        self.create_subscription(Vector3Stamped, 'platform/integrator_velocity',
                                 self._on_velocity, qos)

    def _store_vector(self, topic: str, msg: Vector3Stamped) -> None:
        v = msg.vector
        self.records[topic].add(_seconds(msg.header.stamp), v.x, v.y, v.z)

    def _on_gimbal(self, msg: JointState) -> None:
        self.records['platform/gimbal'].add(_seconds(msg.header.stamp), msg.position[0],
                                            msg.velocity[0])

    def _on_heading(self, msg: Imu) -> None:
        q = msg.orientation
        self.records['sim/truth/heading'].add(_seconds(msg.header.stamp),
                                              float(quaternion_to_heading((q.x, q.y, q.z, q.w))))

    def _on_velocity(self, msg: Vector3Stamped) -> None:
        self._store_vector('platform/integrator_velocity', msg)
        if self._index_future is None and _seconds(msg.header.stamp) >= self.index_at_s:
            self._index_future = self._index_client.call_async(Trigger.Request())
            self._index_future.add_done_callback(self._on_index_reply)

    def _on_index_reply(self, future) -> None:
        reply = future.result()
        self.index_reply = ('' if reply.success else 'REFUSED: ') + reply.message

    def received(self) -> dict[str, int]:
        return {topic: len(r.stamps) for topic, r in self.records.items()}


def run(executor: SingleThreadedExecutor, simulator: PlatformSimulator,
        monitor: PlatformMonitor, timeout_s: float) -> float:
    """Spin until the simulator finished and all it published arrived; return wall seconds."""
    start = time.monotonic()

    def complete() -> bool:
        received = monitor.received()
        return simulator.finished and all(received[t] >= n for t, n in simulator.published.items())

    while not complete() and time.monotonic() - start < timeout_s:
        executor.spin_once(timeout_sec=0.05)
    return time.monotonic() - start


def single_gyrocompass_table(monitor: PlatformMonitor, every_s: float) -> list[dict[str, float]]:
    """One row every ``every_s`` of simulation time: readings, heading estimate, error."""
    rec = monitor.records
    rows = []
    for t in sorted(rec['platform/integrator_velocity'].values):
        if abs(t / every_s - round(t / every_s)) > 1e-9:
            continue
        try:
            ax, ay, _ = rec['platform/tilt'].values[t]
            vx, vy, _ = rec['platform/integrator_velocity'].values[t]
            gimbal, _ = rec['platform/gimbal'].values[t]
            (truth,) = rec['sim/truth/heading'].values[t]
        except KeyError:               # a message of this instant was lost
            continue
        chi = math.atan2(vy, vx)
        heading = chi - gimbal
        rows.append(dict(t=t, ax=ax / ARCMIN, ay=ay / ARCMIN, vx=vx, vy=vy,
                         gimbal=math.degrees(gimbal), chi=math.degrees(chi) % 360.0,
                         heading=math.degrees(heading) % 360.0, truth=math.degrees(truth) % 360.0,
                         error=math.degrees(float(wrap_pi(heading - truth)))))
    return rows


def print_report(rows, simulator: PlatformSimulator, monitor: PlatformMonitor, wall_s: float) -> None:
    """Print the table and the summary (real-time factor, messages per topic)."""
    print('single gyrocompassing (chi = atan2(Vy, Vx); heading = chi - gimbal angle)')
    print('{:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>7} {:>8} {:>7} {:>8}'.format(
        't [s]', "ax [']", "ay [']", 'Vx [m/s]', 'Vy [m/s]', 'gimbal', 'chi', 'heading', 'true',
        'error'), ' (angles in deg)')
    for r in rows:
        print(f"{r['t']:7.0f} {r['ax']:9.3f} {r['ay']:9.3f} {r['vx']:9.2f} {r['vy']:9.2f} "
              f"{r['gimbal']:8.3f} {r['chi']:7.2f} {r['heading']:8.2f} {r['truth']:7.2f} "
              f"{r['error']:8.2f}")
    print(f'platform/index: {monitor.index_reply or "not called"}')
    print(f'wall time {wall_s:.2f} s, achieved real-time factor '
          f'{simulator.achieved_real_time_factor():.1f} (requested '
          f'{simulator.options.real_time_factor:g}), over DDS '
          f'({get_rmw_implementation_identifier()})')
    received = monitor.received()
    print(f"{'topic':<30} {'published':>9} {'received':>9} {'lost':>5}")
    for topic in TOPICS:
        sent = simulator.published[topic]
        print(f'{topic:<30} {sent:9d} {received[topic]:9d} {sent - received[topic]:5d}')


def parse_args(argv=None) -> DemoOptions:
    d = DemoOptions()
    p = argparse.ArgumentParser(prog='gyrocompass_demo', description=__doc__.split('\n')[0])
    p.add_argument('--real-time-factor', type=float, default=d.real_time_factor)
    p.add_argument('--duration', type=float, default=d.duration_s, help='simulated seconds')
    p.add_argument('--index-at', type=float, default=d.index_at_s,
                   help='simulation time of the 180 deg turn [s]')
    p.add_argument('--every', type=float, default=d.every_s, help='table row interval [s]')
    p.add_argument('--params-file', help='ROS params file (default: the paper case)')
    p.add_argument('--domain-id', type=int, help='ROS domain id (default: ROS_DOMAIN_ID or 0)')
    a = p.parse_args(argv)
    if a.params_file and not os.path.isfile(a.params_file):
        p.error(f'no such params file: {a.params_file}')
    return DemoOptions(a.real_time_factor, a.duration, a.index_at, a.every, a.params_file,
                       a.domain_id)


def main(argv=None) -> int:
    options = parse_args(argv)
    context = make_context(options.domain_id)
    executor = SingleThreadedExecutor(context=context)
    try:
        try:
            simulator = start_simulator(context, options)
        except ParameterError as exc:
            print(f'gyrocompass_demo: {exc}')
            return 1
        monitor = PlatformMonitor(context, options.index_at_s, simulator.options.qos_depth)
        for node in (simulator, monitor):
            executor.add_node(node)
        timeout_s = 30.0 + 3.0 * options.duration_s / options.real_time_factor
        wall_s = run(executor, simulator, monitor, timeout_s)
        print_report(single_gyrocompass_table(monitor, options.every_s), simulator, monitor, wall_s)
        lost = sum(simulator.published[t] - n for t, n in monitor.received().items())
        return 0 if simulator.finished and lost == 0 else 1
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
