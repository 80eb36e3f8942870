"""The main job's report: errors against the truth, the first run's table, the summary."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from rclpy.utilities import get_rmw_implementation_identifier

from gyrocompass_ros.contract import (ALIGNMENT_TOPICS, DIAGNOSTICS_TOPIC, GIMBAL_TOPIC,
                                      HEADING_TOPIC, SIMULATOR_TOPICS, TILT_TOPIC,
                                      TRUTH_HEADING_TOPIC, VELOCITY_TOPIC)
from gyrocompass_ros.core.angles import wrap_pi
from gyrocompass_ros.core.units import ARCMIN
from gyrocompass_ros.nodes.alignment import AlignmentNode
from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator

from .monitor import Observed

if TYPE_CHECKING:
    from .runner import DemoOptions

BOUND_DEG = 0.1                 # the paper's accuracy goal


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
    real_time_factor: float     # sim time / wall time from t = 0 published to the run's end
    holds: int                  # times the governor held the simulator back
    wall_s: float               # the whole run, its start included
    start_s: float              # wall time until t = 0 was published (discovery, the wait)
    lost: dict[str, int]
    finished: bool
    bag: str = ''


def heading_errors(monitor: Observed) -> tuple[np.ndarray, np.ndarray]:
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
                  monitor: Observed) -> dict[str, int]:
    """Published minus received, per topic; ``samples fed`` for the alignment's input."""
    received = monitor.received()
    lost = {topic: n - received[topic] for topic, n in simulator.published.items()}
    lost.update({topic: n - received[topic] for topic, n in alignment.published.items()
                 if topic != DIAGNOSTICS_TOPIC})
    lost['samples fed'] = simulator.published[TILT_TOPIC] - alignment.samples
    return lost


def summarize(method: str, simulator: PlatformSimulator, alignment: AlignmentNode,
              monitor: Observed, wall_s: float, holds: int = 0, start_s: float = 0.0) -> RunResult:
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
        real_time_factor=t_end / (wall_s - start_s) if wall_s > start_s else math.nan, holds=holds,
        wall_s=wall_s, start_s=start_s,
        lost=lost_messages(simulator, alignment, monitor), finished=simulator.finished)


def run_table(monitor: Observed, every_s: float) -> list[dict[str, float]]:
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
                   monitor: Observed) -> None:
    """Per topic: published, received by the observer (monitor or recorder), lost (run 1)."""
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
          f"alignment/heading - sim/truth/heading at the last sample; sigma the estimator's; "
          f't(<= {BOUND_DEG:g}) = first time after which |error| stays within {BOUND_DEG:g} deg; '
          f'rtf = sim time / wall time from t = 0 to the last sample taken; start = wall time '
          f'before t = 0 (discovery, the wait for subscribers)')
    print(f"{'method':<20} {'t [s]':>6} {'heading':>8} {'error':>7} {'sigma':>7} {'aligned':>8} "
          f"{'t(<=0.1)':>9} {'t(<=0.2)':>9} {'result':>8} {'rtf':>6} {'start':>6} {'wall [s]':>8} "
          f"{'lost':>5}")

    def when(t):
        return f'{t:9.1f}' if math.isfinite(t) else f'{"never":>9}'
    for r in results:
        print(f'{r.method:<20} {r.t_end:6.1f} {_num(r.heading_deg, 8, 3)} {_num(r.error_deg, 7, 3)} '
              f'{_num(r.sigma_deg, 7, 3)} {r.time_aligned_s or "-":>8} {when(r.time_to_bound_s)} '
              f'{when(r.time_to_twice_s)} {r.result:>8} {r.real_time_factor:6.1f} {r.start_s:6.2f} '
              f'{r.wall_s:8.2f} {sum(r.lost.values()):5d}')
    for r in results:
        print(f'  {r.method}: platform/index {r.index}; simulator held back {r.holds} times'
              + (f'; bag {r.bag}' if r.bag else ''))
