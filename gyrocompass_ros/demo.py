"""``gyrocompass_demo``: the paper's 15-min headline case over real DDS, in one process.

For each alignment method (default ``double``, ``kalman_two_position`` and ``kalman``,
the consistent single-position filter) a fresh run of the same nodes in one executor:

1. :func:`make_context` - an rclpy Context with localhost-only discovery (once);
2. :func:`start_simulator` - the ``platform_simulator`` node at a large real-time
   factor, holding at t = 0 until the other nodes have subscribed;
3. :func:`start_alignment` - the ``alignment`` node on sim time (``use_sim_time``),
   which commands the 180 deg turn through ``platform/index`` when its method wants it;
4. :class:`RunMonitor` - subscribes to every simulator and alignment topic and counts
   what arrives; :func:`start_recorder` - the ``recorder`` node writing the run to a bag
   (``out/main_job_<time>/<method>`` unless ``--no-record``);
5. :func:`run` - spins until the simulator finished and everything published arrived;
   a :class:`PaceGovernor` holds the simulator back while the alignment lags (a busy
   machine), so the turn is commanded on time;
6. :func:`summarize` / :func:`print_summary` - per method the final heading, its error
   against ``sim/truth/heading``, its sigma, the sim time after which the error stays
   within 0.1 deg, the achieved real-time factor and the messages lost;
   :func:`run_table` / :func:`print_table` - for the first run, a row every ``every_s``
   of sim time: the readings, single gyrocompassing (chi = atan2(Vy, Vx), tens of
   degrees off with the paper's 3 deg/h drifts, DESIGN.md §1) and the alignment.

The simulator runs ``duration_s + margin_s`` (930 s): double gyrocompassing counts its
340 s in position 2 from the end of the turn, and the turn starts when the
``platform/index`` call arrives, a few steps after the schedule asked for it.
"""
from __future__ import annotations

import argparse
import datetime
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Vector3Stamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.utilities import get_rmw_implementation_identifier
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from gyrocompass_ros.contract import (ALIGNMENT_STATUS, ALIGNMENT_TOPICS, CLOCK_TOPIC,
                                      DIAGNOSTICS_TOPIC, DRIFT_TOPIC, GIMBAL_TOPIC,
                                      HEADING_DEG_TOPIC, HEADING_TOPIC, SIMULATOR_TOPICS, TILT_TOPIC,
                                      TRUTH_DRIFT_TOPIC, TRUTH_HEADING_TOPIC, VELOCITY_TOPIC,
                                      joint_values, stamp_s)
from gyrocompass_ros.core.params import ARCMIN, ParameterError
from gyrocompass_ros.core.platform import wrap_pi
from gyrocompass_ros.core.rep103 import quaternion_to_heading
from gyrocompass_ros.nodes.alignment import AlignmentNode
from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator
from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos

METHODS = ('double', 'kalman_two_position', 'kalman')
BOUND_DEG = 0.1                 # the paper's accuracy goal


@dataclass
class DemoOptions:
    """What the demo runs; the defaults are the paper's headline case."""
    real_time_factor: float = 100.0
    duration_s: float = 900.0
    margin_s: float = 30.0
    every_s: float = 60.0
    methods: tuple[str, ...] = METHODS
    params_file: str | None = None
    domain_id: int | None = None
    record_dir: str | None = 'out'      # bags go to <record_dir>/main_job_<time>/<method>


def make_context(domain_id: int | None = None) -> Context:
    """An initialised rclpy Context restricted to this machine."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    return context


def _params_args(options: DemoOptions):
    return ['--ros-args', '--params-file', options.params_file] if options.params_file else None


def start_simulator(context: Context, options: DemoOptions,
                    subscribers: int = 1) -> PlatformSimulator:
    """The simulator node; it waits for ``subscribers`` subscriptions of
    ``platform/integrator_velocity`` before stepping, and stops at duration + margin."""
    return PlatformSimulator(context=context, cli_args=_params_args(options), parameter_overrides=[
        Parameter('real_time_factor', value=float(options.real_time_factor)),
        Parameter('duration_s', value=float(options.duration_s + options.margin_s)),
        Parameter('wait_for_subscribers', value=subscribers),
    ])


def start_alignment(context: Context, options: DemoOptions, method: str) -> AlignmentNode:
    """The alignment node on sim time with ``method``; ``duration_s`` is the alignment's."""
    return AlignmentNode(context=context, cli_args=_params_args(options), parameter_overrides=[
        Parameter('use_sim_time', value=True),
        Parameter('method', value=method),
        Parameter('duration_s', value=float(options.duration_s)),
    ])


def start_recorder(context: Context, path: Path):
    """The recorder node (sim-time stamps) writing every contract topic to ``path``."""
    from gyrocompass_ros.nodes.recorder import Recorder
    rclpy.logging.set_logger_level('recorder', LoggingSeverity.WARN)    # one line per topic
    return Recorder(context=context, parameter_overrides=[
        Parameter('use_sim_time', value=True),
        Parameter('output_dir', value=str(path)),
        Parameter('queue_depth', value=5000),
    ])


def _imu_heading(msg: Imu) -> float:
    q = msg.orientation
    return float(quaternion_to_heading((q.x, q.y, q.z, q.w)))


@dataclass
class Record:
    """What the monitor keeps of one topic: the received stamps and values by stamp."""
    stamps: list[float] = field(default_factory=list)
    values: dict[float, tuple] = field(default_factory=dict)

    def add(self, t: float, *value) -> None:
        self.stamps.append(t)
        self.values[t] = value


class RunMonitor(Node):
    """Subscribes to every simulator and alignment topic and keeps what arrives.

    ``records`` holds the simulator topics and ``alignment/heading`` by stamp;
    ``diagnostics`` the ``alignment`` status key/values by stamp; ``counts`` how many
    messages arrived on the other alignment topics.
    """

    def __init__(self, context: Context, depth: int):
        super().__init__('run_monitor', context=context)
        self.records = {topic: Record() for topic in (*SIMULATOR_TOPICS, HEADING_TOPIC)}
        self.diagnostics: list[tuple[float, int, dict]] = []
        self.counts = {topic: 0 for topic in (HEADING_DEG_TOPIC, DRIFT_TOPIC)}
        qos = sensor_qos(depth)
        latched = heading_qos()
        deep_latched = QoSProfile(depth=depth, reliability=latched.reliability,
                                  durability=latched.durability)
        self.create_subscription(ClockMsg, CLOCK_TOPIC,
                                 lambda m: self.records[CLOCK_TOPIC].add(stamp_s(m.clock)), qos)
        self.create_subscription(Vector3Stamped, TILT_TOPIC,
                                 lambda m: self._store_vector(TILT_TOPIC, m), qos)
        self.create_subscription(JointState, GIMBAL_TOPIC, self._on_gimbal, qos)
        self.create_subscription(Imu, TRUTH_HEADING_TOPIC, self._on_truth, qos)
        self.create_subscription(Vector3Stamped, TRUTH_DRIFT_TOPIC,
                                 lambda m: self._store_vector(TRUTH_DRIFT_TOPIC, m), qos)
        self.create_subscription(Imu, HEADING_TOPIC, self._on_heading, deep_latched)
        self.create_subscription(Float64, HEADING_DEG_TOPIC,
                                 lambda m: self._count(HEADING_DEG_TOPIC), deep_latched)
        self.create_subscription(Vector3Stamped, DRIFT_TOPIC,
                                 lambda m: self._count(DRIFT_TOPIC), qos)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, qos)
        # last, so the simulator (waiting for this one) starts with all topics matched
        self.create_subscription(Vector3Stamped, VELOCITY_TOPIC,
                                 lambda m: self._store_vector(VELOCITY_TOPIC, m), qos)

    def _count(self, topic: str) -> None:
        self.counts[topic] += 1

    def _store_vector(self, topic: str, msg: Vector3Stamped) -> None:
        v = msg.vector
        self.records[topic].add(stamp_s(msg.header.stamp), v.x, v.y, v.z)

    def _on_gimbal(self, msg: JointState) -> None:
        values = joint_values(msg)
        if values is not None:
            self.records[GIMBAL_TOPIC].add(stamp_s(msg.header.stamp), *values)

    def _on_truth(self, msg: Imu) -> None:
        self.records[TRUTH_HEADING_TOPIC].add(stamp_s(msg.header.stamp), _imu_heading(msg))

    def _on_heading(self, msg: Imu) -> None:
        self.records[HEADING_TOPIC].add(stamp_s(msg.header.stamp), _imu_heading(msg),
                                        math.sqrt(msg.orientation_covariance[8]))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == ALIGNMENT_STATUS:
                level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
                self.diagnostics.append((stamp_s(msg.header.stamp), level,
                                         {kv.key: kv.value for kv in status.values}))

    def received(self) -> dict[str, int]:
        """Messages received per topic (simulator and alignment outputs)."""
        out = {topic: len(r.stamps) for topic, r in self.records.items()}
        out.update(self.counts)
        out[DIAGNOSTICS_TOPIC] = len(self.diagnostics)
        return out

    def diagnostics_at(self, t: float) -> dict:
        """The last ``alignment`` status stamped at or before ``t`` (empty if none)."""
        last = {}
        for stamp, _, values in self.diagnostics:
            if stamp > t + 1e-9:
                break
            last = values
        return last


class PaceGovernor:
    """Hold the simulator back while the alignment lags behind it.

    The simulator is paced by the wall clock and catches up greedily; in one executor
    on a busy machine it can starve its consumers, and the turn command then comes
    late (the turn starts when ``platform/index`` is served).  Called from the spin
    loop, this drops the simulator's ``real_time_factor`` to ``hold`` while the
    alignment is more than ``max_lag_s`` of sim time behind and restores it once the
    lag is below ``resume_lag_s``.  On an idle machine it never acts.
    """

    def __init__(self, simulator: PlatformSimulator, alignment: AlignmentNode, factor: float,
                 max_lag_s: float = 5.0, resume_lag_s: float = 1.0, hold: float = 1.0):
        self.simulator, self.alignment, self.factor = simulator, alignment, factor
        self.max_lag_s, self.resume_lag_s, self.hold = max_lag_s, resume_lag_s, hold
        self.holding = False
        self.holds = 0

    def lag_s(self) -> float:
        """Sim time published but not yet fed to the estimator [s]."""
        fed = self.alignment.last_stamp_s
        return self.simulator.t - (fed if math.isfinite(fed) else -self.simulator.model.h)

    def __call__(self) -> None:
        lag = self.lag_s()
        if not self.holding and lag > self.max_lag_s and not self.simulator.finished:
            self._set(self.hold)
            self.holding = True
            self.holds += 1
        elif self.holding and lag <= self.resume_lag_s:
            self._set(self.factor)
            self.holding = False

    def _set(self, factor: float) -> None:
        self.simulator.set_parameters([Parameter('real_time_factor', value=float(factor))])


def run(executor: SingleThreadedExecutor, simulator: PlatformSimulator, alignment: AlignmentNode,
        monitor: RunMonitor, timeout_s: float, governor: PaceGovernor | None = None) -> float:
    """Spin until the simulator finished, the alignment took every sample and the monitor
    got everything both published; return the wall seconds."""
    start = time.monotonic()

    def complete() -> bool:
        received = monitor.received()
        return (simulator.finished
                and all(received[t] >= n for t, n in simulator.published.items())
                and alignment.samples + alignment.unmatched >= simulator.published[TILT_TOPIC]
                and all(received[t] >= n for t, n in alignment.published.items()
                        if t != DIAGNOSTICS_TOPIC))

    while not complete() and time.monotonic() - start < timeout_s:
        executor.spin_once(timeout_sec=0.05)
        if governor is not None:
            governor()
    return time.monotonic() - start


@dataclass
class RunResult:
    """One method's run: the final estimate against the truth, timing and accounting."""
    method: str
    t_end: float
    heading_deg: float
    error_deg: float
    sigma_deg: float            # the estimator's (diagnostics heading_sigma_deg)
    time_aligned_s: str
    time_to_bound_s: float      # nan: never within BOUND_DEG for good
    time_to_twice_s: float      # the same for 2 BOUND_DEG
    result: str
    index: str
    real_time_factor: float     # sim time / wall time of the whole run
    holds: int                  # times the governor held the simulator back
    wall_s: float
    lost: dict[str, int]
    finished: bool
    bag: str = ''


def heading_errors(monitor: RunMonitor) -> tuple[np.ndarray, np.ndarray]:
    """Stamps of the truth and the alignment's error there [deg] (nan: no estimate)."""
    truth = monitor.records[TRUTH_HEADING_TOPIC].values
    estimate = monitor.records[HEADING_TOPIC].values
    t = np.array(sorted(truth))
    err = np.array([math.degrees(float(wrap_pi(estimate[s][0] - truth[s][0])))
                    if s in estimate else math.nan for s in t])
    return t, err


def time_to_bound(t: np.ndarray, err: np.ndarray, bound: float = BOUND_DEG) -> float:
    """First time after which ``|err|`` stays within ``bound`` (nan: never)."""
    bad = ~(np.abs(err) <= bound)
    if not bad.any():
        return float(t[0]) if len(t) else math.nan
    last = int(np.flatnonzero(bad)[-1])
    return float(t[last + 1]) if last + 1 < len(t) else math.nan


def lost_messages(simulator: PlatformSimulator, alignment: AlignmentNode,
                  monitor: RunMonitor) -> dict[str, int]:
    """Published minus received, per topic; ``samples fed`` for the alignment's input."""
    received = monitor.received()
    lost = {topic: n - received[topic] for topic, n in simulator.published.items()}
    lost.update({topic: n - received[topic] for topic, n in alignment.published.items()
                 if topic != DIAGNOSTICS_TOPIC})
    lost['samples fed'] = simulator.published[TILT_TOPIC] - alignment.samples
    return lost


def summarize(method: str, simulator: PlatformSimulator, alignment: AlignmentNode,
              monitor: RunMonitor, wall_s: float, holds: int = 0) -> RunResult:
    t, err = heading_errors(monitor)
    estimate = monitor.records[HEADING_TOPIC].values
    t_end = float(t[-1]) if len(t) else math.nan
    heading = math.degrees(estimate[t_end][0]) % 360.0 if t_end in estimate else math.nan
    diag = monitor.diagnostics[-1][2] if monitor.diagnostics else {}
    return RunResult(
        method=method, t_end=t_end, heading_deg=heading,
        error_deg=float(err[-1]) if len(err) else math.nan,
        sigma_deg=float(diag.get('heading_sigma_deg', 'nan')),
        time_aligned_s=diag.get('time_aligned_s', ''),
        time_to_bound_s=time_to_bound(t, err), time_to_twice_s=time_to_bound(t, err, 2 * BOUND_DEG),
        result=alignment.result,
        index={kv.key: kv.value for kv in alignment.diagnostic_status().values}['index'],
        real_time_factor=t_end / wall_s if wall_s > 0 else math.nan, holds=holds, wall_s=wall_s,
        lost=lost_messages(simulator, alignment, monitor), finished=simulator.finished)


def run_table(monitor: RunMonitor, every_s: float) -> list[dict[str, float]]:
    """One row every ``every_s`` of simulation time (and the last sample): readings,
    single gyrocompassing, and the alignment's phase, heading, error and sigma."""
    rec = monitor.records
    stamps = sorted(rec[VELOCITY_TOPIC].values)
    rows = []
    for t in stamps:
        if abs(t / every_s - round(t / every_s)) > 1e-9 and t != stamps[-1]:
            continue
        try:
            ax, ay, _ = rec[TILT_TOPIC].values[t]
            vx, vy, _ = rec[VELOCITY_TOPIC].values[t]
            gimbal, _ = rec[GIMBAL_TOPIC].values[t]
            (truth,) = rec[TRUTH_HEADING_TOPIC].values[t]
        except KeyError:               # a message of this instant was lost
            continue
        chi = math.atan2(vy, vx)
        heading = chi - gimbal
        est, sigma = rec[HEADING_TOPIC].values.get(t, (math.nan, math.nan))
        diag = monitor.diagnostics_at(t)
        rows.append(dict(t=t, ax=ax / ARCMIN, ay=ay / ARCMIN, vx=vx, vy=vy,
                         gimbal=math.degrees(gimbal), chi=math.degrees(chi) % 360.0,
                         heading=math.degrees(heading) % 360.0, truth=math.degrees(truth) % 360.0,
                         error=math.degrees(float(wrap_pi(heading - truth))),
                         phase=diag.get('phase', '-'),
                         est=math.degrees(est) % 360.0 if math.isfinite(est) else math.nan,
                         est_error=(math.degrees(float(wrap_pi(est - truth)))
                                    if math.isfinite(est) else math.nan),
                         sigma=float(diag.get('heading_sigma_deg', 'nan'))))
    return rows


def _num(value: float, width: int, digits: int) -> str:
    return f'{value:{width}.{digits}f}' if math.isfinite(value) else f'{"-":>{width}}'


def print_table(method: str, rows) -> None:
    print(f'run 1, {method}: readings, single gyrocompassing (chi = atan2(Vy, Vx); heading = chi '
          f'- gimbal angle) and the alignment node (angles in deg, sigma its own)')
    print('{:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>7} {:>8} {:>7} {:>8} | {:<9} {:>8} {:>7} {:>7}'.format(
        't [s]', "ax [']", "ay [']", 'Vx [m/s]', 'Vy [m/s]', 'gimbal', 'chi', 'heading', 'true',
        'error', 'phase', 'heading', 'error', 'sigma'))
    for r in rows:
        print(f"{r['t']:7.1f} {r['ax']:9.3f} {r['ay']:9.3f} {r['vx']:9.2f} {r['vy']:9.2f} "
              f"{r['gimbal']:8.3f} {r['chi']:7.2f} {r['heading']:8.2f} {r['truth']:7.2f} "
              f"{r['error']:8.2f} | {r['phase']:<9} {_num(r['est'], 8, 3)} "
              f"{_num(r['est_error'], 7, 3)} {_num(r['sigma'], 7, 3)}")


def print_messages(simulator: PlatformSimulator, alignment: AlignmentNode,
                   monitor: RunMonitor) -> None:
    """Per topic: published, received by the monitor, lost (run 1)."""
    received = monitor.received()
    print(f"{'topic':<30} {'published':>9} {'received':>9} {'lost':>5}")
    rows = [(t, simulator.published[t]) for t in SIMULATOR_TOPICS]
    rows += [(t, alignment.published[t]) for t in ALIGNMENT_TOPICS if t != DIAGNOSTICS_TOPIC]
    for topic, sent in rows:
        print(f'{topic:<30} {sent:9d} {received[topic]:9d} {sent - received[topic]:5d}')
    fed = alignment.samples
    samples = simulator.published[TILT_TOPIC]
    print(f"{'alignment: samples fed':<30} {samples:9d} {fed:9d} {samples - fed:5d}   (rejected messages "
          f'{alignment.rejected_samples}, unmatched samples {alignment.unmatched})')


def print_summary(results: list[RunResult], options: DemoOptions) -> None:
    print()
    print(f'paper case over DDS ({get_rmw_implementation_identifier()}), a fresh simulator per '
          f'method, {options.duration_s + options.margin_s:g} s of sim time each; error = '
          f'alignment/heading - sim/truth/heading at the last sample; sigma the estimator\'s; '
          f't(<= {BOUND_DEG:g}) = first time after which |error| stays within {BOUND_DEG:g} deg')
    print(f"{'method':<20} {'t [s]':>6} {'heading':>8} {'error':>7} {'sigma':>7} {'aligned':>8} "
          f"{'t(<=0.1)':>9} {'t(<=0.2)':>9} {'result':>8} {'rtf':>6} {'wall [s]':>8} {'lost':>5}")

    def when(t):
        return f'{t:9.1f}' if math.isfinite(t) else f'{"never":>9}'
    for r in results:
        print(f'{r.method:<20} {r.t_end:6.1f} {_num(r.heading_deg, 8, 3)} {_num(r.error_deg, 7, 3)} '
              f'{_num(r.sigma_deg, 7, 3)} {r.time_aligned_s or "-":>8} {when(r.time_to_bound_s)} '
              f'{when(r.time_to_twice_s)} {r.result:>8} {r.real_time_factor:6.1f} {r.wall_s:8.2f} '
              f'{sum(r.lost.values()):5d}')
    for r in results:
        print(f'  {r.method}: platform/index {r.index}; simulator held back {r.holds} times'
              + (f'; bag {r.bag}' if r.bag else ''))


def run_method(context: Context, options: DemoOptions, method: str, bag: Path | None):
    """One fresh run of simulator + alignment (+ recorder) with ``method``.

    Returns the result and the nodes (simulator, alignment, monitor, recorder or None),
    not yet destroyed, for the caller's reports.
    """
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    try:
        simulator = start_simulator(context, options, subscribers=3 if bag else 2)
        nodes.append(simulator)
        alignment = start_alignment(context, options, method)
        nodes.append(alignment)
        monitor = RunMonitor(context, simulator.options.qos_depth)
        nodes.append(monitor)
        recorder = start_recorder(context, bag) if bag else None
        if recorder is not None:
            nodes.append(recorder)
        for node in nodes:
            executor.add_node(node)
        sim_s = options.duration_s + options.margin_s
        governor = PaceGovernor(simulator, alignment, options.real_time_factor)
        wall_s = run(executor, simulator, alignment, monitor,
                     30.0 + 3.0 * sim_s / options.real_time_factor, governor)
        result = summarize(method, simulator, alignment, monitor, wall_s, governor.holds)
        if recorder is not None:
            drain(executor, recorder)
            recorder.close()
            missing = sum(max(0, n - recorder.topic_counts.get(recorder.resolve_topic_name(topic), 0))
                          for node in (simulator, alignment) for topic, n in node.published.items())
            result.bag = f'{bag} ({recorder.message_count} messages, {missing} missing)'
        return result, (simulator, alignment, monitor, recorder)
    finally:
        for node in nodes:
            executor.remove_node(node)
        executor.shutdown()


def drain(executor: SingleThreadedExecutor, recorder, quiet_s: float = 0.1,
          timeout_s: float = 2.0) -> None:
    """Spin until the recorder wrote nothing for ``quiet_s`` (or ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    count, since = recorder.message_count, time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - since < quiet_s:
        executor.spin_once(timeout_sec=0.01)
        if recorder.message_count != count:
            count, since = recorder.message_count, time.monotonic()


def parse_args(argv=None) -> DemoOptions:
    d = DemoOptions()
    p = argparse.ArgumentParser(prog='gyrocompass_demo', description=__doc__.split('\n')[0])
    p.add_argument('--real-time-factor', type=float, default=d.real_time_factor)
    p.add_argument('--duration', type=float, default=d.duration_s,
                   help='alignment duration_s [s]; the simulator runs --margin longer')
    p.add_argument('--margin', type=float, default=d.margin_s,
                   help='extra simulated seconds for the turn command latency [s]')
    p.add_argument('--every', type=float, default=d.every_s, help='table row interval [s]')
    p.add_argument('--methods', default=','.join(d.methods),
                   help='comma-separated alignment methods, one fresh run each')
    p.add_argument('--params-file', help='ROS params file (default: the paper case)')
    p.add_argument('--domain-id', type=int, help='ROS domain id (default: ROS_DOMAIN_ID or 0)')
    p.add_argument('--record-dir', default=d.record_dir,
                   help='record each run to <dir>/main_job_<time>/<method> (default: out)')
    p.add_argument('--no-record', action='store_true', help='do not record bags')
    a = p.parse_args(argv)
    if a.params_file and not os.path.isfile(a.params_file):
        p.error(f'no such params file: {a.params_file}')
    methods = tuple(m.strip() for m in a.methods.split(',') if m.strip())
    return DemoOptions(a.real_time_factor, a.duration, a.margin, a.every, methods, a.params_file,
                       a.domain_id, None if a.no_record else a.record_dir)


def main(argv=None) -> int:
    options = parse_args(argv)
    context = make_context(options.domain_id)
    root = None
    if options.record_dir:
        root = Path(options.record_dir) / datetime.datetime.now().strftime('main_job_%Y%m%d_%H%M%S')
    results = []
    try:
        for i, method in enumerate(options.methods):
            try:
                result, nodes = run_method(context, options, method,
                                           root / method if root else None)
            except ParameterError as exc:
                print(f'gyrocompass_demo: {exc}')
                return 1
            results.append(result)
            if i == 0:
                simulator, alignment, monitor, _ = nodes
                print_table(method, run_table(monitor, options.every_s))
                print(f'wall time {result.wall_s:.2f} s, achieved real-time factor '
                      f'{result.real_time_factor:.1f} (requested {options.real_time_factor:g}; '
                      f'simulator held back {result.holds} times for the alignment), '
                      f'over DDS ({get_rmw_implementation_identifier()})')
                print_messages(simulator, alignment, monitor)
            for node in nodes:
                if node is not None:
                    node.destroy_node()
        print_summary(results, options)
        if root:
            print(f'bags: {root}/<method> (replay one with: ros2 run gyrocompass_ros player '
                  f'--ros-args -p bag:={root}/{options.methods[0]})')
        ok = all(r.finished and sum(r.lost.values()) == 0 for r in results)
        return 0 if ok else 1
    finally:
        rclpy.try_shutdown(context=context)
