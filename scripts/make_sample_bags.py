#!/usr/bin/env python3
"""Regenerate the sample bags in ``bags/`` with the real nodes over DDS.

Each scenario runs the live system on a private ``ROS_DOMAIN_ID`` with localhost-only
discovery, every node in its own process:

* ``platform_simulator`` with ``config/paper.yaml`` and the scenario's overrides, at
  ``--real-time-factor``, holding at t = 0 until the recorder, the alignment node and
  this script have subscribed;
* ``alignment`` (``use_sim_time``) with the scenario's method: it commands the
  180 deg turn through ``platform/index`` when its schedule wants it (540 s for
  double gyrocompassing, 40 s for the two-position Kalman filter) and publishes its
  heading, so the bag holds the live result beside the truth;
* ``recorder`` with zstd chunks, recording the contract topics, on simulation time
  (``use_sim_time``): the receive times in the bag are ``/clock`` times, so the bag
  spans the simulated duration and ``player`` (or ``ros2 bag play``) at rate 1 replays
  it in real time, whatever real-time factor recorded it.  (Its discovery and flush
  timers run on the wall clock, so it finds the topics before the first ``/clock``.)

This script subscribes last (that releases the simulator) and waits for the alignment's
heading at the final sample; then the recorder gets SIGINT (it drains and finalises
the bag) and the other two are stopped.  The bag is checked: one message per step on
every simulator topic, and the alignment's heading up to the last step.  The turn
starts when the simulator serves the call, a step or two after the request, so a
regenerated bag may differ from the committed one by that much; ``bags/README.md``
gives the numbers of the committed bags.

    python scripts/make_sample_bags.py                  # all scenarios into bags/
    python scripts/make_sample_bags.py --only paper_two_position --out /tmp/bags
"""
from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARAMS_FILE = ROOT / 'config' / 'paper.yaml'
SIMULATOR_TOPICS = ('/clock', '/platform/tilt', '/platform/integrator_velocity',
                    '/platform/gimbal', '/sim/truth/heading', '/sim/truth/gyro_drift')
ALIGNMENT_TOPICS = ('/alignment/heading', '/alignment/heading_deg', '/alignment/gyro_drift',
                    '/diagnostics')
SENSOR_TOPICS = ('/platform/tilt', '/platform/integrator_velocity', '/platform/gimbal')
STEP_S = 0.5                  # step_s of config/paper.yaml
STARTUP_TIMEOUT_S = 30.0      # every node up and subscribed
STOP_TIMEOUT_S = 15.0         # a process ends after SIGINT


@dataclass(frozen=True)
class Scenario:
    """One sample bag: what the simulator runs and which method aligns it."""
    name: str
    description: str
    duration_s: float
    method: str
    overrides: dict = field(default_factory=dict)


SCENARIOS = (
    Scenario('paper_double', "the paper's headline case (course 30 deg), double "
             'gyrocompassing: 540 s, 18 s turn, 340 s (898 s), recorded for 920 s',
             920.0, 'double'),
    Scenario('paper_two_position', "the paper's headline case (course 30 deg), two-position "
             'Kalman filter: turn at 40 s, 300 s', 300.0, 'kalman_two_position'),
    Scenario('heading250_two_position', 'the headline case at course 250 deg, two-position '
             'Kalman filter: turn at 40 s, 300 s', 300.0, 'kalman_two_position',
             {'vehicle_heading_deg': 250.0}),
)


def ros_args(params: dict) -> list[str]:
    """``-p name:=value`` pairs; floats keep their decimal point (ROS parameters are typed)."""
    out = []
    for name, value in params.items():
        if isinstance(value, bool):
            text = str(value).lower()
        elif isinstance(value, float):
            text = repr(value)
        else:
            text = str(value)
        out += ['-p', f'{name}:={text}']
    return out


class Monitor:
    """Waits for the nodes to be wired up, then follows the alignment's heading."""

    def __init__(self, context):
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.node import Node
        from sensor_msgs.msg import Imu

        from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos

        self.node = Node('sample_bag_monitor', context=context)
        self.heading_stamp_s = -1.0
        self.node.create_subscription(Imu, '/alignment/heading', self._on_heading, heading_qos())
        self._release = lambda: self.node.create_subscription(
            Vector3Stamped, '/platform/integrator_velocity', lambda msg: None, sensor_qos())

    def ready(self) -> bool:
        """True once the graph shows the recorder on every topic and the alignment on the
        sensor topics."""
        def subscribed(node_name, topic):
            return any(info.node_name == node_name
                       for info in self.node.get_subscriptions_info_by_topic(topic))
        return (all(subscribed('recorder', t) for t in SIMULATOR_TOPICS + ALIGNMENT_TOPICS)
                and all(subscribed('alignment', t) for t in SENSOR_TOPICS))

    def release(self) -> None:
        """Subscribe to the velocity topic: the simulator's last awaited subscriber."""
        self._release()

    def _on_heading(self, msg) -> None:
        self.heading_stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def spin_until(executor, predicate, timeout_s: float, what: str) -> None:
    """Spin until ``predicate()``; raise RuntimeError naming ``what`` at the deadline."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError(f'timed out after {timeout_s:g} s waiting for {what}')
        executor.spin_once(timeout_sec=0.01)


def stop(process: subprocess.Popen, name: str) -> None:
    """SIGINT, then wait; a process that does not end is killed and reported."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        raise RuntimeError(f'{name} did not stop within {STOP_TIMEOUT_S:g} s of SIGINT') from None


def node_command(module: str, *args: str) -> list[str]:
    return [sys.executable, '-m', f'gyrocompass_ros.nodes.{module}', '--ros-args', *args]


def record(scenario: Scenario, out: Path, real_time_factor: float, domain_id: int,
           logs: Path) -> None:
    """Record ``scenario`` into the bag directory ``out`` (which must not exist)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    commands = {
        'recorder': node_command('recorder', *ros_args({'output_dir': str(out),
                                                        'compression': 'zstd',
                                                        'use_sim_time': True})),
        'alignment': node_command('alignment', '--params-file', str(PARAMS_FILE), *ros_args(
            {'use_sim_time': True, 'method': scenario.method})),
        'platform_simulator': node_command('platform_simulator', '--params-file', str(PARAMS_FILE),
                                           *ros_args({**scenario.overrides,
                                                      'real_time_factor': real_time_factor,
                                                      'duration_s': scenario.duration_s,
                                                      'wait_for_subscribers': 3})),
    }
    processes = {}
    for name, command in commands.items():
        with open(logs / f'{name}.log', 'w') as log:
            processes[name] = subprocess.Popen(command, env=env, stderr=log)
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)
    monitor = Monitor(context)
    try:
        executor.add_node(monitor.node)
        spin_until(executor, monitor.ready, STARTUP_TIMEOUT_S,
                   'the recorder and the alignment node to subscribe')
        monitor.release()
        wall0 = time.monotonic()
        spin_until(executor, lambda: monitor.heading_stamp_s >= scenario.duration_s - STEP_S / 2,
                   STARTUP_TIMEOUT_S + 3 * scenario.duration_s / real_time_factor,
                   f'the alignment heading at {scenario.duration_s:g} s')
        print(f'  simulated {scenario.duration_s:g} s in {time.monotonic() - wall0:.1f} s',
              file=sys.stderr)
    finally:
        executor.shutdown()
        monitor.node.destroy_node()      # its subscription must not count for the next run
        rclpy.try_shutdown(context=context)
        for name, process in processes.items():     # the recorder first: it drains
            stop(process, name)
    if processes['recorder'].returncode != 0:
        raise RuntimeError(f"recorder exited with {processes['recorder'].returncode}")


def check(scenario: Scenario, out: Path) -> None:
    """Raise RuntimeError unless every simulator topic has one message per step and the
    alignment's heading reaches the last step."""
    from gyrocompass_ros.bag import BagReader

    expected = int(round(scenario.duration_s / STEP_S)) + 1
    with BagReader(out) as reader:
        counts = {t: reader.topics[t].message_count if t in reader.topics else 0
                  for t in SIMULATOR_TOPICS}
        if short := {t: n for t, n in counts.items() if n != expected}:
            raise RuntimeError(f'{out}: expected {expected} messages per topic, got {short}')
        if '/alignment/heading' not in reader.topics:
            raise RuntimeError(f'{out}: no /alignment/heading recorded')
        last = max(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                   for *_, m in reader.decoded_messages(['/alignment/heading']))
    if last < scenario.duration_s - STEP_S / 2:
        raise RuntimeError(f'{out}: the recorded alignment heading ends at {last:g} s')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, default=ROOT / 'bags', help='directory of the bags')
    parser.add_argument('--only', action='append', choices=[s.name for s in SCENARIOS],
                        help='only this scenario (repeatable)')
    parser.add_argument('--real-time-factor', type=float, default=10.0,
                        help='simulator speed (the turn command takes a step or two at 10x; at 50x on a '
                        'loaded machine the reply took 12 s of sim time, and the turn moved with it)')
    parser.add_argument('--domain-id', type=int, default=1 + os.getpid() % 36,
                        help='ROS_DOMAIN_ID of the first scenario, the next ones count up '
                        '(default: 1..36 from the pid; the tests use 40 and up)')
    parser.add_argument('--force', action='store_true', help='replace existing bags')
    args = parser.parse_args(argv)
    scenarios = [s for s in SCENARIOS if not args.only or s.name in args.only]
    args.out.mkdir(parents=True, exist_ok=True)
    for k, scenario in enumerate(scenarios):
        out = args.out / scenario.name
        if out.exists():
            if not args.force:
                print(f'{out} exists (use --force to replace it)', file=sys.stderr)
                return 1
            shutil.rmtree(out)
        print(f'recording {scenario.name}: {scenario.description}', file=sys.stderr)
        logs = Path(tempfile.mkdtemp(prefix=f'{scenario.name}_logs_'))
        try:
            record(scenario, out, args.real_time_factor, args.domain_id + k, logs)
            check(scenario, out)
        except RuntimeError as exc:
            print(f'{scenario.name}: {exc} (node logs in {logs})', file=sys.stderr)
            return 1
        shutil.rmtree(logs)
        size = sum(f.stat().st_size for f in out.iterdir())
        print(f'  {out}: {size / 1e6:.2f} MB', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
