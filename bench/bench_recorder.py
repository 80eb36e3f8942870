"""Benchmark the recorder node: sustained throughput, loss and memory.

The recorder runs as its own process (``python -m gyrocompass_ros.nodes.recorder``,
default topics = the contract's), and a publisher process publishes the contract
topics at a fixed total rate: ``/clock`` and the five platform/sim topics share the
rate, the three alignment topics run at 10 Hz and ``/diagnostics`` at 1 Hz.  While it
runs, the recorder's resident memory and CPU time are sampled from ``/proc`` once a
second; at the end the recorder gets SIGINT, and the bag is read back and compared
with what was published.

    python bench/bench_recorder.py                       # 2500 msg/s for 90 s
    python bench/bench_recorder.py --rate 5000 --duration 30 --compression zstd

Prints one line per figure: published and recorded rates, messages lost (per topic
if any), RSS at start / peak / end and its trend, and the recorder's CPU share.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FAST_TOPICS = ('/clock', 'platform/tilt', 'platform/integrator_velocity',
               'platform/gimbal', 'sim/truth/heading', 'sim/truth/gyro_drift')
SLOW_TOPICS = ('alignment/heading', 'alignment/heading_deg', 'alignment/gyro_drift')
SLOW_HZ = 10.0
DIAGNOSTICS_HZ = 1.0
CLK_TCK = os.sysconf('SC_CLK_TCK')
STARTUP_S = 10.0


def publish(rate: float, duration: float) -> None:
    """Publisher process: wait for the recorder to match, publish, print the counts."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.event_handler import PublisherEventCallbacks
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Float64

    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    sensor = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    kinds = {'/clock': Clock, 'platform/tilt': Vector3Stamped,
             'platform/integrator_velocity': Vector3Stamped, 'platform/gimbal': JointState,
             'sim/truth/heading': Imu, 'sim/truth/gyro_drift': Vector3Stamped,
             'alignment/heading': Imu, 'alignment/heading_deg': Float64,
             'alignment/gyro_drift': Vector3Stamped, '/diagnostics': DiagnosticArray}
    matched = dict.fromkeys(kinds, 0)
    pubs = {}
    for topic, kind in kinds.items():
        def on_matched(info, topic=topic):
            matched[topic] = info.current_count
        pubs[topic] = node.create_publisher(
            kind, topic, latched if topic.startswith('alignment/heading') else sensor,
            event_callbacks=PublisherEventCallbacks(matched=on_matched))
    deadline = time.monotonic() + 60
    while min(matched.values()) < 1:
        if time.monotonic() > deadline:
            raise SystemExit(f'recorder did not match: {matched}')
        rclpy.spin_once(node, timeout_sec=0.05)

    msgs = {topic: kind() for topic, kind in kinds.items()}
    msgs['platform/gimbal'].name = ['azimuth']
    msgs['platform/gimbal'].position = [0.0]
    msgs['/diagnostics'].status = [DiagnosticStatus(name='alignment', message='bench')]
    counts = dict.fromkeys(kinds, 0)
    schedule = [(FAST_TOPICS, rate / len(FAST_TOPICS)), (SLOW_TOPICS, SLOW_HZ),
                (('/diagnostics',), DIAGNOSTICS_HZ)]
    start = time.monotonic()
    while (elapsed := time.monotonic() - start) < duration:
        for topics, hz in schedule:
            for topic in topics:
                while counts[topic] < elapsed * hz:
                    msg = msgs[topic]
                    if topic == '/clock':
                        msg.clock.nanosec = counts[topic] % 10**9
                    elif topic != 'alignment/heading_deg' and topic != '/diagnostics':
                        msg.header.stamp.nanosec = counts[topic] % 10**9
                    pubs[topic].publish(msg)
                    counts[topic] += 1
        time.sleep(0.001)
    elapsed = time.monotonic() - start
    for pub in pubs.values():
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    print(json.dumps({'elapsed_s': elapsed,
                      'counts': {node.resolve_topic_name(t): n for t, n in counts.items()}}),
          flush=True)
    node.destroy_node()
    rclpy.shutdown()


def proc_sample(pid: int) -> tuple[float, float]:
    """(RSS in MiB, CPU seconds) of a process."""
    with open(f'/proc/{pid}/status') as f:
        rss_kib = next(int(line.split()[1]) for line in f if line.startswith('VmRSS:'))
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return rss_kib / 1024.0, (int(fields[11]) + int(fields[12])) / CLK_TCK


def slope_per_min(samples):
    """Least-squares slope (MiB/min) of (t, rss) samples."""
    n = len(samples)
    if n < 2:
        return 0.0
    mt = sum(t for t, _ in samples) / n
    mr = sum(r for _, r in samples) / n
    var = sum((t - mt) ** 2 for t, _ in samples)
    return 60.0 * sum((t - mt) * (r - mr) for t, r in samples) / var


def bench(rate: float, duration: float, compression: str, domain: int) -> None:
    from gyrocompass_ros.bag import BagReader

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    bag = Path(tempfile.mkdtemp(prefix='bench_recorder_')) / 'bag'
    recorder = subprocess.Popen(
        [sys.executable, '-m', 'gyrocompass_ros.nodes.recorder', '--ros-args',
         '-p', f'output_dir:={bag}', '-p', f'compression:={compression}',
         '--log-level', 'warn'], env=env)
    publisher = subprocess.Popen(
        [sys.executable, __file__, '--publish', '--rate', str(rate),
         '--duration', str(duration)], env=env, stdout=subprocess.PIPE, text=True)
    samples = []
    start = time.monotonic()
    while publisher.poll() is None:
        samples.append((time.monotonic() - start, *proc_sample(recorder.pid)))
        time.sleep(1.0)
    report = json.loads(publisher.stdout.read().strip().splitlines()[-1])
    recorder.send_signal(signal.SIGINT)
    recorder.wait(timeout=60)

    with BagReader(bag) as reader:
        recorded = {t: m.message_count for t, m in reader.topics.items()}
        span_s = (reader.end_ns - reader.start_ns) * 1e-9
    published = report['counts']
    lost = {t: n - recorded.get(t, 0) for t, n in published.items() if n != recorded.get(t, 0)}
    total_pub, total_rec = sum(published.values()), sum(recorded.values())
    # The first seconds hold the start-up of both processes; judge memory after them.
    steady = [(t, rss) for t, rss, _ in samples if t >= STARTUP_S] or \
        [(t, rss) for t, rss, _ in samples]
    rss = [r for _, r in steady]
    cpu_s = samples[-1][2] - samples[0][2]
    cpu_span = samples[-1][0] - samples[0][0]
    print(f'bench_recorder: {duration:.0f} s at {rate:.0f} msg/s requested, '
          f'compression {compression}, bag {bag}')
    print(f'published : {total_pub} messages in {report["elapsed_s"]:.1f} s '
          f'= {total_pub / report["elapsed_s"]:.0f} msg/s over {len(published)} topics')
    print(f'recorded  : {total_rec} messages over {span_s:.1f} s of bag time '
          f'= {total_rec / span_s:.0f} msg/s sustained')
    print(f'lost      : {total_pub - total_rec}' + (f' {lost}' if lost else ''))
    print(f'RSS (MiB) : at {STARTUP_S:.0f} s {rss[0]:.1f}, peak {max(rss):.1f}, '
          f'end {rss[-1]:.1f}, trend {slope_per_min(steady):+.2f} MiB/min')
    print(f'CPU       : recorder {100 * cpu_s / cpu_span:.0f} % of one core')


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, default=2500.0, help='total msg/s (default 2500)')
    parser.add_argument('--duration', type=float, default=90.0, help='seconds (default 90)')
    parser.add_argument('--compression', default='none', choices=('none', 'zstd', 'lz4'))
    parser.add_argument('--domain', type=int, default=90 + os.getpid() % 10,
                        help='ROS_DOMAIN_ID for both processes')
    parser.add_argument('--publish', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.publish:
        publish(args.rate, args.duration)
    else:
        bench(args.rate, args.duration, args.compression, args.domain)


if __name__ == '__main__':
    main()
