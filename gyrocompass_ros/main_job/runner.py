"""One run of the main job per method: context, nodes, the pace governor, the spin loop."""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import LoggingSeverity
from rclpy.node import Node
from rclpy.parameter import Parameter

from gyrocompass_ros.contract import DIAGNOSTICS_TOPIC, TILT_TOPIC
from gyrocompass_ros.nodes.alignment import AlignmentNode
from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator

from .monitor import RecordedRun, RunMonitor
from .report import summarize

# the rows: a method, or a named schedule of one (its alignment parameters on top of the params file)
SCHEDULES = {
    # config/multi_position.yaml's schedule
    'multi_position': ('kalman_two_position', {'index_count': 5, 'index_period_s': 180.0}),
}
METHODS = ('double', 'kalman_two_position', 'multi_position')


def method_of(row: str) -> tuple[str, dict]:
    """The alignment method of a row (a method, or a name of :data:`SCHEDULES`) and its overrides."""
    return SCHEDULES.get(row, (row, {}))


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
    """The alignment node on sim time with ``method`` (or a schedule of :data:`SCHEDULES`);
    ``duration_s`` is the alignment's."""
    method, overrides = method_of(method)
    return AlignmentNode(context=context, cli_args=_params_args(options), parameter_overrides=[
        Parameter('use_sim_time', value=True),
        Parameter('method', value=method),
        Parameter('duration_s', value=float(options.duration_s)),
    ] + [Parameter(k, value=v) for k, v in overrides.items()])


def start_recorder(context: Context, path: Path):
    """The recorder node (sim-time stamps) writing every contract topic to ``path``."""
    from gyrocompass_ros.nodes.recorder import Recorder
    rclpy.logging.set_logger_level('recorder', LoggingSeverity.WARN)    # one line per topic
    return Recorder(context=context, parameter_overrides=[
        Parameter('use_sim_time', value=True),
        Parameter('output_dir', value=str(path)),
        Parameter('queue_depth', value=5000),
    ])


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


GOVERNOR_EVERY = 8      # spin_once calls (callbacks) between two looks of the governor


def run(executor: SingleThreadedExecutor, simulator: PlatformSimulator, alignment: AlignmentNode,
        monitor: RunMonitor | RecordedRun, timeout_s: float,
        governor: PaceGovernor | None = None) -> tuple[float, float]:
    """Spin until the simulator finished, the alignment took every sample and the observer
    got everything both published; return the wall seconds of the whole run and of its
    start (until the simulator published t = 0: discovery, the wait for subscribers).

    The loop does little per callback (the run's pace is its cost per sample): the
    completion test only once the simulator has finished, the governor every
    ``GOVERNOR_EVERY`` callbacks (its limits are seconds of sim time, many samples).
    """
    start = time.monotonic()
    started = None

    def complete() -> bool:
        if not simulator.finished:
            return False
        received = monitor.received()
        return (all(received[t] >= n for t, n in simulator.published.items())
                and alignment.samples + alignment.unmatched >= simulator.published[TILT_TOPIC]
                and all(received[t] >= n for t, n in alignment.published.items()
                        if t != DIAGNOSTICS_TOPIC))

    k = 0
    while not complete() and time.monotonic() - start < timeout_s:
        executor.spin_once(timeout_sec=0.05)
        if started is None and simulator.published[TILT_TOPIC]:
            started = time.monotonic()
        k += 1
        if governor is not None and k % GOVERNOR_EVERY == 0:
            governor()
    end = time.monotonic()
    return end - start, (started if started is not None else end) - start


class RunNodes(NamedTuple):
    """What a run was made of, for the caller's reports; ``destroy()`` when done."""
    simulator: PlatformSimulator
    alignment: AlignmentNode
    monitor: RunMonitor | RecordedRun
    recorder: object | None

    def destroy(self) -> None:
        for node in (self.simulator, self.alignment, self.monitor, self.recorder):
            if isinstance(node, Node):
                node.destroy_node()


def run_method(context: Context, options: DemoOptions, method: str, bag: Path | None):
    """One fresh run of simulator + alignment + an observer of every topic with ``method``:
    the recorder writing ``bag`` (its bag is what the run received), or without a bag a
    :class:`~gyrocompass_ros.main_job.monitor.RunMonitor`.

    Returns the result and the :class:`RunNodes`, not yet destroyed, for the caller's reports.
    """
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    try:
        simulator = start_simulator(context, options, subscribers=2)     # alignment + observer
        nodes.append(simulator)
        alignment = start_alignment(context, options, method)
        nodes.append(alignment)
        if bag:
            recorder = start_recorder(context, bag)
            nodes.append(recorder)
            monitor = RecordedRun(recorder)
        else:
            recorder = None
            monitor = RunMonitor(context, simulator.options.qos_depth)
            nodes.append(monitor)
        for node in nodes:
            executor.add_node(node)
        sim_s = options.duration_s + options.margin_s
        governor = PaceGovernor(simulator, alignment, options.real_time_factor)
        wall_s, start_s = run(executor, simulator, alignment, monitor,
                              30.0 + 3.0 * sim_s / options.real_time_factor, governor)
        if recorder is not None:
            drain(executor, recorder)
            recorder.close()
            monitor.load()
        result = summarize(method, simulator, alignment, monitor, wall_s, governor.holds, start_s)
        if recorder is not None:
            missing = sum(max(0, n - recorder.topic_counts.get(recorder.resolve_topic_name(topic), 0))
                          for node in (simulator, alignment) for topic, n in node.published.items())
            result.bag = f'{bag} ({recorder.message_count} messages, {missing} missing)'
        return result, RunNodes(simulator, alignment, monitor, recorder)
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
