"""The IMU messages a second the strapdown alignment node sustains, the recorder running (issue 23;
prints figures, asserts nothing).

    python bench/bench_strapdown_node.py                          # 200 Hz at 50, 100, 150, 200x
    python bench/bench_strapdown_node.py --rtf 100 --duration 600   # one factor, 600 s of simulation

Three processes, as on a robot: ``imu_simulator`` (its own process, paced at ``--rtf``),
``recorder`` (its own process, recording ``imu/data_raw``, ``/clock`` and the alignment's
topics) and the ``alignment`` node with ``input:=imu`` in this process (its own executor, so its
counters can be read while it runs).  Per factor, over ``--duration`` seconds of simulation:

- offered: the IMU messages a second the simulator achieved (its log's real-time factor x rate);
- taken: what the alignment node received, and what the recorder wrote (from its bag): lost =
  sent - taken (reliable DDS with a deep history: a loss is a history overflow);
- backlog: messages the node had not yet taken when the simulator published its last one,
  and how long (wall) it took to take them -- the node sustains the rate when both are small
  (under a second's worth) and nothing is lost;
- the node's CPU per message (this thread's CPU time over the run / messages), and the batches
  (messages taken per executor callback);
- the CPU each process used from t = 0 to the end per IMU message sent (every thread: DDS's
  included; "node" is this process, the alignment node and its DDS threads), their sum, and the
  messages a second two otherwise idle cores could carry at that cost ("2-core/s": 2 s over the
  sum), a figure the other work on a shared machine moves less than the wall-clock rate;
- the load average (1 min) before and after the row.

With ``--capacity`` the node takes nothing while the simulator publishes (``--duration`` of
messages wait in its 40000-deep history), then takes them all as fast as it can: "offered/s" is
then the node's own rate (messages over the wall time it took), which the simulator's pace on a
shared 2-core machine does not bound.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RATE = 200.0


def proc_cpu_s(pid: int) -> float:
    """CPU time (user + system, every thread) a live process has used [s] (Linux ``/proc``)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run_one(rtf: float, duration: float, domain: int, capacity: bool = False, mode: str = '',
            sim_args=(), threads: bool = False) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from gyrocompass_ros.bag import BagReader
    from gyrocompass_ros.nodes.strapdown_alignment import StrapdownAlignmentNode

    sent = int(duration * RATE) + 1
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    out = Path(tempfile.mkdtemp(prefix='bench_sd_')) / 'bag'
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = StrapdownAlignmentNode(context=ctx, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('input', value='imu'),
        Parameter('sample_rate_hz', value=RATE)])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    topics = "['/clock', '/imu/data_raw', '/alignment/heading', '/alignment/heading_deg', '/diagnostics']"
    rec = subprocess.Popen([sys.executable, '-m', 'gyrocompass_ros.nodes.recorder', '--ros-args',
                            '-p', 'use_sim_time:=true', '-p', f'output_dir:={out}', '-p', f'topics:={topics}',
                            '-p', 'queue_depth:=40000', '-p', 'take_batch:=2000'], env=env,
                           stderr=subprocess.PIPE, text=True)
    sim = subprocess.Popen([sys.executable, '-m', 'gyrocompass_ros.nodes.imu_simulator', '--ros-args',
                            '-p', f'real_time_factor:={float(rtf)}', '-p', f'duration_s:={float(duration)}',
                            '-p', f'sample_rate_hz:={RATE}', '-p', 'wait_for_subscribers:=2',
                            '-p', 'qos_depth:=40000', *sim_args],
                           env=dict(env, RMW_FASTRTPS_PUBLICATION_MODE=mode) if mode else env,
                           stderr=subprocess.PIPE, text=True)
    lines, finished = [], threading.Event()
    started = {}

    def read():
        for line in sim.stderr:
            lines.append(line)
            if 'subscribers matched' in line:       # t = 0: the CPU from here on is the messages'
                started.update(simulator=proc_cpu_s(sim.pid), recorder=proc_cpu_s(rec.pid),
                               alignment=time.process_time())
            if 'reached duration_s' in line:
                finished.set()
    threading.Thread(target=read, daemon=True).start()
    cpu0 = time.thread_time()
    deadline = time.monotonic() + duration + 60
    while not finished.is_set() and time.monotonic() < deadline:
        if capacity:              # the node does not take anything: the messages wait in its history
            time.sleep(0.05)
        else:
            ex.spin_once(timeout_sec=0.01)
    at_end = node.received['imu/data_raw']
    t_end = time.monotonic()
    cpu0 = time.thread_time() if capacity else cpu0
    while node.received['imu/data_raw'] < sent and time.monotonic() < t_end + 60:
        ex.spin_once(timeout_sec=0.01)
    drain = time.monotonic() - t_end
    cpu = time.thread_time() - cpu0
    for _ in range(100):                 # the last headings and diagnostics out to the recorder
        ex.spin_once(timeout_sec=0.01)
    # the recorder is done when its bag has stopped growing (it flushes every 0.5 s) for 2 s
    size, quiet_since = -1, time.monotonic()
    while time.monotonic() - quiet_since < 2.0 and time.monotonic() < t_end + 60:
        now = sum(f.stat().st_size for f in out.glob('*.mcap')) if out.exists() else 0
        if now != size:
            size, quiet_since = now, time.monotonic()
        ex.spin_once(timeout_sec=0.1)
    if threads:               # where each process's CPU went, by thread (DDS's are named dds.*)
        for name, pid in (('sim', sim.pid), ('rec', rec.pid), ('node', os.getpid())):
            rows = []
            for task in Path(f'/proc/{pid}/task').iterdir():
                comm = (task / 'comm').read_text().strip()
                f = (task / 'stat').read_text().rsplit(')', 1)[1].split()
                rows.append((int(f[11]) + int(f[12]), comm))
            print(f'{name}: CPU ticks by thread', sorted(rows, reverse=True)[:6], file=sys.stderr)
    cpus = dict(simulator=proc_cpu_s(sim.pid), recorder=proc_cpu_s(rec.pid),
                alignment=time.process_time())
    cpus = {k: v - started.get(k, math.nan) for k, v in cpus.items()}
    sim.terminate()
    sim.wait(20)
    rec.send_signal(2)
    rec.wait(30)
    got = node.received['imu/data_raw']
    batches = node.batches
    status = node.session.status()
    ex.remove_node(node)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    with BagReader(out) as bag:
        counts = {t: m.message_count for t, m in bag.topics.items()}
    achieved = [float(m.group(1)) for m in (re.search(r'real-time factor ([\d.]+)', x) for x in lines) if m]
    factor = achieved[-1] if achieved else float('nan')
    if capacity:                  # what the node took per second of its own, from a full history
        factor = (sent - at_end) / max(drain, 1e-9) / RATE
    return dict(rtf=rtf, achieved=factor, offered=factor * RATE, sent=sent, taken=got,
                recorded=counts.get('/imu/data_raw', 0), backlog=sent - at_end, drain_s=drain,
                cpu_us=cpu / max(got, 1) * 1e6, per_batch=got / max(batches, 1),
                proc_us={k: v / sent * 1e6 for k, v in cpus.items()}, result=status[1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rtf', type=float, nargs='*', default=[50.0, 100.0, 150.0, 200.0])
    ap.add_argument('--duration', type=float, default=300.0, help='simulated seconds per factor')
    ap.add_argument('--domain', type=int, default=int(os.environ.get('GC_TEST_DOMAIN_BASE', '1')) + 11)
    ap.add_argument('--capacity', action='store_true',
                    help='the node takes nothing while the simulator runs (the messages wait in its '
                    '40000-deep history), then takes them as fast as it can: "offered/s" is then its '
                    'rate, the recorder recording meanwhile')
    ap.add_argument('--publication-mode', default='', choices=['', 'SYNCHRONOUS', 'ASYNCHRONOUS'],
                    help="the simulator's Fast DDS publication mode (default: the simulator's own)")
    ap.add_argument('--clock-period', type=float, default=None,
                    help="the simulator's clock_period_s (default: its own)")
    ap.add_argument('--threads', action='store_true', help="print each process's busiest threads")
    ap.add_argument('--repeat', type=int, default=1, help='rows per factor')
    args = ap.parse_args(argv)
    sim_args = [] if args.clock_period is None else ['-p', f'clock_period_s:={args.clock_period}']
    print(f'{"rtf":>6} {"achieved":>8} {"offered/s":>10} {"sent":>7} {"taken":>7} {"recorded":>8} '
          f'{"lost":>5} {"backlog":>7} {"drain s":>7} {"cpu us/msg":>10} {"msg/batch":>9} '
          f'{"sim/rec/node/all us/msg":>24} {"2-core/s":>8} {"load":>10}  result')
    for rtf in [f for f in args.rtf for _ in range(args.repeat)]:
        load0 = os.getloadavg()[0]
        r = run_one(rtf, args.duration, args.domain, args.capacity, args.publication_mode, sim_args,
                   args.threads)
        lost = r['sent'] - min(r['taken'], r['recorded'])
        p = r['proc_us']
        total = math.nan if args.capacity else sum(p.values())    # waiting, the history full: not a cost
        print(f"{r['rtf']:6.0f} {r['achieved']:8.1f} {r['offered']:10.0f} {r['sent']:7d} {r['taken']:7d} "
              f"{r['recorded']:8d} {lost:5d} {r['backlog']:7d} {r['drain_s']:7.2f} {r['cpu_us']:10.1f} "
              f"{r['per_batch']:9.1f} {p['simulator']:5.0f}/{p['recorder']:3.0f}/{p['alignment']:3.0f}/"
              f"{total:4.0f}{'':7} {2e6 / total:8.0f} {load0:4.1f}-{os.getloadavg()[0]:<4.1f}  {r['result']}",
              flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
