#!/usr/bin/env python3
"""Helper of scripts/two_hosts.sh: the second host's view of a run.

Subscribes (like the alignment node, from the other namespace) to the simulator's
topics and to the alignment's heading and diagnostics, until the alignment's heading
reaches ``--duration`` of simulation time or ``--timeout`` wall seconds pass; then
drains for up to ``--drain`` seconds, until every simulator topic has all its
``duration / step + 1`` messages and a diagnostics message reports the last sample
(under loss, reliable DDS repairs what this host lost a heartbeat period -- 3 s -- later,
so the last messages and diagnostics seen at the end are late); then prints one JSON line:
messages received per topic, when the turn was made (first gimbal sample with a non-zero
rate), the last heading's error against ``sim/truth/heading`` at the nearest received
stamp, its sigma, and the alignment's last ``/diagnostics`` values.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter

TURN_RATE = 0.05      # rad/s: the 10 deg/s slew, not the vehicle swing (0.8 deg/s)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--duration', type=float, required=True)
    parser.add_argument('--timeout', type=float, required=True)
    parser.add_argument('--step', type=float, default=0.5, help="the simulator's step_s")
    parser.add_argument('--drain', type=float, default=20.0)
    args = parser.parse_args(argv)

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState

    from gyrocompass_ros.core.rep103 import quaternion_to_heading
    from gyrocompass_ros.contract import stamp_ns
    from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos

    rclpy.init()
    node = Node('two_hosts_monitor')
    received: Counter[str] = Counter()
    truth: dict[int, float] = {}
    headings: dict[int, tuple[float, float]] = {}     # stamp -> (heading, sigma)
    state = dict(turn_made=None, heading=None, sigma=None, stamp=-1.0, diag={})

    def heading_of(msg):
        q = msg.orientation
        return float(quaternion_to_heading((q.x, q.y, q.z, q.w)))

    def count(topic, then=None):
        def on_message(msg):
            received[topic] += 1
            if then is not None:
                then(msg)
        return on_message

    def on_gimbal(msg):
        if state['turn_made'] is None and msg.velocity and abs(msg.velocity[0]) > TURN_RATE:
            state['turn_made'] = stamp_ns(msg.header.stamp) * 1e-9

    def on_truth(msg):
        truth[stamp_ns(msg.header.stamp)] = heading_of(msg)

    def on_heading(msg):
        state['stamp'] = stamp_ns(msg.header.stamp) * 1e-9
        state['stamp_ns'] = stamp_ns(msg.header.stamp)
        state['heading'] = heading_of(msg)
        state['sigma'] = math.sqrt(msg.orientation_covariance[8])
        headings[stamp_ns(msg.header.stamp)] = (state['heading'], state['sigma'])

    def on_diag(msg):
        for status in msg.status:
            if status.name == 'alignment':
                state['diag'] = {kv.key: kv.value for kv in status.values}
                state['level'] = int.from_bytes(status.level, 'little') \
                    if isinstance(status.level, bytes) else int(status.level)

    qos = sensor_qos()
    node.create_subscription(Clock, '/clock', count('/clock'), qos)
    node.create_subscription(Vector3Stamped, 'platform/tilt', count('platform/tilt'), qos)
    node.create_subscription(Vector3Stamped, 'platform/integrator_velocity',
                             count('platform/integrator_velocity'), qos)
    node.create_subscription(JointState, 'platform/gimbal', count('platform/gimbal', on_gimbal), qos)
    node.create_subscription(Imu, 'sim/truth/heading', count('sim/truth/heading', on_truth), qos)
    node.create_subscription(Vector3Stamped, 'sim/truth/gyro_drift',
                             count('sim/truth/gyro_drift'), qos)
    node.create_subscription(Imu, 'alignment/heading', count('alignment/heading', on_heading),
                             heading_qos())
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 100)

    deadline = time.monotonic() + args.timeout
    try:
        while time.monotonic() < deadline and state['stamp'] < args.duration - 0.25:
            rclpy.spin_once(node, timeout_sec=0.05)
        expected = int(round(args.duration / args.step)) + 1
        topics = ('/clock', 'platform/tilt', 'platform/integrator_velocity', 'platform/gimbal',
                  'sim/truth/heading', 'sim/truth/gyro_drift')

        def drained() -> bool:
            try:
                last = float(state['diag'].get('stamp_s', ''))
            except ValueError:                # no sample yet: ''
                return False
            return (all(received[t] >= expected for t in topics)
                    and last >= args.duration - args.step / 2)
        end = time.monotonic() + args.drain   # the last diagnostics and truth
        while time.monotonic() < end and not drained():
            rclpy.spin_once(node, timeout_sec=0.05)
        state['drained'] = drained()
    except KeyboardInterrupt:
        pass
    # the error at the last stamp with both a heading and its truth (the vehicle swings
    # 1 deg in 8 s: a neighbouring stamp's truth is no reference)
    error_deg, sigma, at = None, state['sigma'], None
    if common := set(headings) & set(truth):
        at = max(common)
        heading, sigma = headings[at]
        error = (heading - truth[at] + math.pi) % (2 * math.pi) - math.pi
        error_deg = math.degrees(error)
    print(json.dumps({
        'received': dict(received), 'turn_made_s': state['turn_made'],
        'last_heading_stamp_s': state['stamp'], 'error_deg': error_deg,
        'error_stamp_s': at * 1e-9 if at is not None else None,
        'sigma_deg': math.degrees(sigma) if sigma is not None else None,
        'diagnostics': state['diag'], 'timed_out': state['stamp'] < args.duration - 0.25,
        'drained': state.get('drained', False),
    }))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
