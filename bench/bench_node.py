"""Where one sample's time goes in the alignment node, in the main job, and how long a
node takes to be ready (prints figures; asserts nothing).

    python bench/bench_node.py                        # the node alone, three methods, 930 s each
    python bench/bench_node.py --methods double --duration 300
    python bench/bench_node.py --main-job             # the main job's process per step, by node
    python bench/bench_node.py --start                # start-to-ready, cold and warm

Times are this thread's CPU time (``time.thread_time_ns``), so idle waits and the time
other processes hold the cores do not count: the figures are what a sample costs.  They
still move with the machine's load (caches and the cores' sibling threads are shared:
+40 % at a load average of 7 on this 2-core machine), less than wall time does.  A
stage's time is exclusive: it does not count the stages it calls.

**The node alone** (default): the alignment node runs in its own ``SingleThreadedExecutor``
over real DDS (one process, Fast DDS delivers in-process).  The feeder is the real
``platform_simulator`` node, not spun by its wall timer: the bench steps its model and
publishes one step at a time (``/clock``, the three sensor topics and the truth, as the
simulator does), then spins the alignment's executor until the node has taken that
sample, and times only that spin.  The simulator's ``platform/index`` service is served
between steps, so the node commands its turn as in the main job.  Stages:

- ``rclpy: executor``: building the wait set, waiting, dispatching (what is left of the spin);
- ``rclpy: take + deserialise``: ``Executor._take_subscription`` (CDR -> Python message);
- ``rclpy: /clock``: the time source's ``/clock`` callback (the node runs on sim time);
- ``callbacks: message -> values``: the node's subscription callbacks themselves;
- ``matching and gate``: ``InputGate.offer`` (checks, stamp matching);
- ``estimator step``: ``Estimator.update``;
- ``feed: bookkeeping``: the rest of ``AlignmentSession._feed`` (counters, events, schedule, log lines);
- ``index command``: ``AlignmentSession.command_index`` and the reply;
- ``publishing``: ``_publish_estimate`` (heading, heading_deg, drift: messages and publish);
- ``diagnostics``: ``_publish_diagnostics`` (snapshot, status, KeyValues, publish) and the
  timers that call it (stale check).

**The main job** (``--main-job``): ``main_job.runner.run_method`` as ``scripts/main_job`` runs
it (simulator, alignment and recorder in one executor, at ``--real-time-factor``; with
``--no-record`` the monitor node instead of the recorder, its callbacks all rclpy's),
per step: each node's callbacks, rclpy's take and executor, the pace governor; and the
run's real-time factor and losses as the main job reports them.

**Start-to-ready** (``--start``): the wall time from starting an ``alignment`` process
(``python -m gyrocompass_ros.nodes.alignment``) to the end of its constructor (its
subscriptions exist: the stamp of its last start-up log line), and to its subscription
of ``platform/integrator_velocity`` being matched by a publisher in this process (what a
simulator with ``wait_for_subscribers`` waits for; DDS discovery adds to it, at times
the 3 s of a missed announcement).  Cold: numba's cache is empty (``NUMBA_CACHE_DIR`` a
fresh directory), so the node compiles its kernels before it subscribes; warm: the next
starts, which load them.  The node's own log line says how long its kernels took.  These
are wall times: run them on a quiet machine.
"""
from __future__ import annotations

import argparse
import functools
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import Executor, SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.time_source import TimeSource  # noqa: E402

from gyrocompass_ros.core.readings import InputGate  # noqa: E402
from gyrocompass_ros.core.session import AlignmentSession  # noqa: E402
from gyrocompass_ros.nodes.alignment import AlignmentNode  # noqa: E402
from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator  # noqa: E402

METHODS = ('double', 'kalman_two_position', 'kalman')
RCLPY_EXECUTOR = 'rclpy: executor'


# The bench's clock: this thread's CPU time, so that other processes sharing the machine
# (preemption) and idle waits do not count; the figures are what a sample costs.
CLOCK_NS = time.thread_time_ns


class Stages:
    """Exclusive CPU time of this thread per stage of nested, wrapped calls [ns]."""

    def __init__(self):
        self.ns: Counter[str] = Counter()
        self.calls: Counter[str] = Counter()
        self._stack: list[int] = []

    def wrap(self, stage: str, fn):
        perf = CLOCK_NS
        stack, ns, calls = self._stack, self.ns, self.calls

        @functools.wraps(fn)       # rclpy reads the callback's signature
        def timed(*args, **kwargs):
            t0 = perf()
            stack.append(0)
            try:
                return fn(*args, **kwargs)
            finally:
                dt = perf() - t0
                ns[stage] += dt - stack.pop()
                calls[stage] += 1
                if stack:
                    stack[-1] += dt
        return timed

    def reset(self) -> None:
        self.ns.clear()
        self.calls.clear()


# class attributes wrapped before the nodes exist (subscriptions keep bound methods)
NODE_STAGES = {
    '_on_tilt': 'callbacks: message -> values', '_on_velocity': 'callbacks: message -> values',
    '_on_gimbal': 'callbacks: message -> values', '_receive': 'callbacks: message -> values',
    '_on_index_reply': 'index command', '_publish_estimate': 'publishing',
    '_publish_diagnostics': 'diagnostics', '_on_diag_timer': 'diagnostics', '_on_wall_timer': 'diagnostics',
}
SESSION_STAGES = {'_feed': 'feed: bookkeeping', 'command_index': 'index command'}
ORDER = ('rclpy: executor', 'rclpy: take + deserialise', 'rclpy: /clock', 'callbacks: message -> values',
         'matching and gate', 'estimator step', 'feed: bookkeeping', 'index command', 'publishing',
         'diagnostics')


def instrument(stages: Stages) -> None:
    for name, stage in NODE_STAGES.items():
        setattr(AlignmentNode, name, stages.wrap(stage, getattr(AlignmentNode, name)))
    for name, stage in SESSION_STAGES.items():
        setattr(AlignmentSession, name, stages.wrap(stage, getattr(AlignmentSession, name)))
    InputGate.offer = stages.wrap('matching and gate', InputGate.offer)
    TimeSource.clock_callback = stages.wrap('rclpy: /clock', TimeSource.clock_callback)
    Executor._take_subscription = stages.wrap('rclpy: take + deserialise', Executor._take_subscription)


def run(method: str, duration_s: float, stages: Stages) -> dict:
    """One alignment of ``duration_s`` fed step by step; the per-sample figures."""
    context = Context()
    rclpy.init(context=context)
    sim_exec = SingleThreadedExecutor(context=context)
    node_exec = SingleThreadedExecutor(context=context)
    try:
        # wait_for_subscribers above any count: the simulator's own timer never steps
        sim = PlatformSimulator(context=context, parameter_overrides=[
            Parameter('wait_for_subscribers', value=100), Parameter('duration_s', value=duration_s)])
        node = AlignmentNode(context=context, parameter_overrides=[
            Parameter('use_sim_time', value=True), Parameter('method', value=method),
            Parameter('duration_s', value=min(duration_s, 900.0))])
        node.estimator.update = stages.wrap('estimator step', node.estimator.update)
        sim_exec.add_node(sim)
        node_exec.add_node(node)
        deadline = time.monotonic() + 20.0
        while sim._matched['platform/integrator_velocity'] < 1 and time.monotonic() < deadline:
            sim_exec.spin_once(timeout_sec=0.01)
            node_exec.spin_once(timeout_sec=0.01)
        stages.reset()
        spin_ns = 0
        steps = 0
        while True:
            sample = sim.model.sample()
            sim._publish(sample)                 # the simulator's own messages
            taken = sum(node.received.values()) + 3         # the sample's three messages
            t0 = CLOCK_NS()
            while sum(node.received.values()) < taken:
                node_exec.spin_once(timeout_sec=1.0)
            spin_ns += CLOCK_NS() - t0
            steps += 1
            if sim.finished:
                break
            sim_exec.spin_once(timeout_sec=0)     # platform/index, if called
            sim.model.step()
        t0 = CLOCK_NS()
        for _ in range(20):                       # what the last sample left ready
            node_exec.spin_once(timeout_sec=0)
        spin_ns += CLOCK_NS() - t0
        node_ns = sum(stages.ns.values())
        out = {stage: stages.ns[stage] / steps / 1e3 for stage in ORDER if stage != RCLPY_EXECUTOR}
        out[RCLPY_EXECUTOR] = (spin_ns - node_ns) / steps / 1e3
        out['total'] = spin_ns / steps / 1e3
        out['steps'] = steps
        out['result'] = node.result
        out['published'] = dict(node.published)
        return out
    finally:
        for ex in (sim_exec, node_exec):
            for n in list(ex.get_nodes()):
                ex.remove_node(n)
                n.destroy_node()
            ex.shutdown()
        context.try_shutdown()


def bench_main_job(methods, record: bool, factor: float) -> None:
    """The main job's process (``runner.run_method``: simulator, alignment and recorder, or
    the monitor, in one executor) per step, by node: the CPU time of each node's callbacks
    (exclusive of rclpy's take), rclpy's share, and the main thread's CPU time."""
    import tempfile as _tempfile
    from gyrocompass_ros.main_job import runner
    from gyrocompass_ros.nodes import recorder as recorder_module

    stages = Stages()
    for name in ('_on_tilt', '_on_velocity', '_on_gimbal', '_on_diag_timer', '_on_wall_timer',
                 '_publish_diagnostics', '_on_index_reply'):
        setattr(AlignmentNode, name, stages.wrap('alignment', getattr(AlignmentNode, name)))
    PlatformSimulator._tick = stages.wrap('simulator', PlatformSimulator._tick)
    PlatformSimulator._on_index = stages.wrap('simulator', PlatformSimulator._on_index)
    writer_callback = recorder_module.Recorder._writer_callback
    recorder_module.Recorder._writer_callback = (
        lambda self, topic: stages.wrap('recorder', writer_callback(self, topic)))
    recorder_module.Recorder._flush = stages.wrap('recorder', recorder_module.Recorder._flush)
    Executor._take_subscription = stages.wrap('rclpy: take + deserialise', Executor._take_subscription)
    TimeSource.clock_callback = stages.wrap('rclpy: /clock', TimeSource.clock_callback)
    run = runner.run
    figures = {}

    def timed_run(executor, simulator, alignment, monitor, timeout_s, governor=None):
        executor.spin_once = stages.wrap('rclpy: executor', executor.spin_once)
        if governor is not None:
            governor = stages.wrap('main job: governor', governor)
        stages.reset()
        cpu = time.thread_time()
        wall, start = run(executor, simulator, alignment, monitor, timeout_s, governor)
        steps = simulator.published['platform/tilt']
        figures.update({k: v / steps / 1e3 for k, v in stages.ns.items()}, steps=steps,
                       wall=(wall - start) / steps * 1e6, cpu=(time.thread_time() - cpu) / steps * 1e6)
        return wall, start

    runner.run = timed_run
    options = runner.DemoOptions(real_time_factor=factor, methods=tuple(methods))
    print(f'main job at {factor:g}x ({"recorder running" if record else "no recorder"}), '
          'CPU microseconds per step (a stage excludes what it calls)')
    rows = ('simulator', 'alignment', 'recorder', 'rclpy: take + deserialise', 'rclpy: /clock',
            'rclpy: executor', 'main job: governor')
    table = {}
    context = runner.make_context()
    try:
        with _tempfile.TemporaryDirectory() as out:
            for method in methods:
                result, nodes = runner.run_method(context, options, method,
                                                  Path(out) / method if record else None)
                nodes.destroy()
                table[method] = dict(figures, rtf=result.real_time_factor, lost=sum(result.lost.values()))
    finally:
        context.try_shutdown()
        runner.run = run
    print(f"{'':<30}" + ''.join(f'{m:>22}' for m in methods))
    for row in rows:
        print(f'{row:<30}' + ''.join(f'{table[m].get(row, 0.0):22.1f}' for m in methods))
    print(f"{'wall per step (from t = 0)':<30}" + ''.join(f"{table[m]['wall']:22.1f}" for m in methods))
    print(f"{'main thread CPU per step':<30}" + ''.join(f"{table[m]['cpu']:22.1f}" for m in methods))
    print(f"{'real-time factor (main job)':<30}" + ''.join(f"{table[m]['rtf']:22.1f}" for m in methods))
    print(f"{'messages lost':<30}" + ''.join(f"{table[m]['lost']:22d}" for m in methods))


def start_to_ready(method: str, cache_dir: str, timeout_s: float = 120.0) -> tuple[float, float, str]:
    """Seconds from starting an alignment process to the end of its constructor and to its
    velocity subscription being matched, and the node's line about its kernels."""
    from rclpy.event_handler import PublisherEventCallbacks
    from geometry_msgs.msg import Vector3Stamped
    from gyrocompass_ros.contract import VELOCITY_TOPIC
    from gyrocompass_ros.nodes.qos import sensor_qos

    ns = f'/bench_{os.getpid()}_{time.monotonic_ns() % 10**9}'
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    matched = []
    node = rclpy.create_node('bench_ready', namespace=ns, context=context)
    events = PublisherEventCallbacks(
        matched=lambda info: matched.append(time.monotonic()) if info.current_count else None)
    node.create_publisher(Vector3Stamped, VELOCITY_TOPIC, sensor_qos(), event_callbacks=events)
    executor.add_node(node)
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, ROS_DOMAIN_ID=str(context.get_domain_id()))
    t0, t0_epoch = time.monotonic(), time.time()
    proc = subprocess.Popen([sys.executable, '-m', 'gyrocompass_ros.nodes.alignment', '--ros-args',
                             '-r', f'__ns:={ns}', '-p', 'use_sim_time:=true', '-p', f'method:={method}'],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        while not matched and time.monotonic() - t0 < timeout_s and proc.poll() is None:
            executor.spin_once(timeout_sec=0.005)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        context.try_shutdown()
    line = next((ln.split(']: ', 1)[-1] for ln in err.splitlines() if 'kernels ready' in ln), '?')
    # "[INFO] [<epoch s>] [alignment]: alignment by ...": the constructor's last line
    ready = next((float(ln.split('] [', 2)[1]) - t0_epoch for ln in err.splitlines()
                  if ']: alignment by ' in ln), math.nan)
    return ready, (matched[0] - t0 if matched else math.nan), line


def bench_start(methods, warm_starts: int = 3) -> None:
    print('start-to-ready [s]: process start -> constructor done (subscriptions exist) / -> matched')
    for method in methods:
        with tempfile.TemporaryDirectory() as cache:
            cold = start_to_ready(method, cache)
            warm = [start_to_ready(method, cache) for _ in range(warm_starts)]
        print(f'  {method:<20} cold {cold[0]:5.2f} / {cold[1]:5.2f}   ({cold[2]})')
        ready = [w[0] for w in warm]
        match = [w[1] for w in warm]
        print(f"  {'':<20} warm {min(ready):5.2f}-{max(ready):.2f} / {min(match):.2f}-{max(match):.2f} "
              f'({warm[-1][2]})')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--methods', default=','.join(METHODS))
    ap.add_argument('--duration', type=float, default=930.0, help='simulated seconds per method')
    ap.add_argument('--start', action='store_true', help='start-to-ready times (cold and warm) only')
    ap.add_argument('--main-job', action='store_true',
                    help="the main job's process per step, by node (instead of the node alone)")
    ap.add_argument('--no-record', action='store_true', help='--main-job without the recorder')
    ap.add_argument('--real-time-factor', type=float, default=100.0, help='--main-job: requested pace')
    args = ap.parse_args(argv)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    methods = [m.strip() for m in args.methods.split(',') if m.strip()]
    if args.start:
        bench_start(methods)
        return 0
    for name in ('alignment', 'platform_simulator', 'recorder'):
        rclpy.logging.set_logger_level(name, rclpy.logging.LoggingSeverity.WARN)
    if args.main_job:
        bench_main_job(methods, not args.no_record, args.real_time_factor)
        return 0
    stages = Stages()
    instrument(stages)
    results = {m: run(m, args.duration, stages) for m in methods}
    print(f'alignment node alone, one sample (one step of {args.duration:g} s of the paper case), '
          f'CPU microseconds per sample')
    print(f"{'stage':<30}" + ''.join(f'{m:>22}' for m in methods))
    for stage in (*ORDER, 'total'):
        print(f'{stage:<30}' + ''.join(f'{results[m][stage]:22.1f}' for m in methods))
    print(f"{'samples':<30}" + ''.join(f"{results[m]['steps']:22d}" for m in methods))
    print(f"{'result':<30}" + ''.join(f"{results[m]['result']:>22}" for m in methods))
    for m in methods:
        print(f"  {m}: published {results[m]['published']}")
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
