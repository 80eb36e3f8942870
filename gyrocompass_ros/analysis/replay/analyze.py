"""What ``analyze`` does with a platform bag (``analysis.cli.analyze`` is the command): each
method over the bag's samples, its schedule fitted to the recorded turn
(:func:`.bag_replay.bag_schedule`), as :class:`MethodResult`; the report's bag description,
table and CSV files (the plots in :mod:`.analyze_plots`); progress lines on stderr for long
work.
"""
from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...bag import BagError
from ...core.estimators import estimator_class, make_estimator
from ...core.params import AlignmentParams
from ...core.procedure import Trace
from ...core.units import DEG, DEG_PER_H
from .bag_replay import STEP_TOLERANCE, BagStreams, Schedule, bag_schedule, live_trace, \
    run_over_samples, turns

PROG = 'analyze'
BOUND_DEG = 0.1                  # the paper's accuracy goal
PROGRESS_MIN_SAMPLES = 20_000
LIVE_LABEL = 'alignment_node'      # the recorded live output of the alignment node


class Progress:
    """Prints ``analyze: <what>  10% (n/total)`` on stderr at every tenth of the work.

    Parameters
    ----------
    what : str
        What is being done.
    min_total : int
        Print only if the work has at least this many items (0: always).
    """

    def __init__(self, what: str, min_total: int):
        self.what = what
        self.min_total = min_total
        self._next = 1

    def __call__(self, done: int, total: int) -> None:
        if total <= 0 or total < self.min_total:
            return
        while self._next <= 10 and done * 10 >= self._next * total:
            print(f'{PROG}: {self.what} {self._next * 10:3d}% ({done}/{total})', file=sys.stderr)
            self._next += 1


@dataclass
class MethodResult:
    """One method over one bag.

    Attributes
    ----------
    label : str
        The estimator's name (``double``, ``kalman_consistent``, ``kalman_paper``,
        ``kalman_two_position``, ``single``), or ``alignment_node`` for the node's live
        output recorded in the bag.
    schedule : Schedule
        How it was run over the bag's turn.
    trace : Trace or None
        Its time series (None if the method could not run over this bag).
    wall_s : float
        Time it took to run [s].
    """

    label: str
    schedule: Schedule
    trace: Trace | None
    wall_s: float

    def final(self) -> dict:
        """The values of the last sample fed (nan where there is no estimate).

        Keys: ``time_s``, ``heading_deg``, ``truth_deg``, ``error_deg``, ``sigma_deg``,
        ``time_to_bound_s`` (from when ``|error| <= 0.1 deg`` to the end), ``time_aligned_s``
        (sigma below ``aligned_sigma_deg``), ``drift_x_deg_h``, ``drift_y_deg_h``,
        ``drift_x_sigma_deg_h``, ``drift_y_sigma_deg_h``.
        """
        keys = ('time_s', 'heading_deg', 'truth_deg', 'error_deg', 'sigma_deg', 'time_to_bound_s',
                'time_aligned_s', 'drift_x_deg_h', 'drift_y_deg_h', 'drift_x_sigma_deg_h',
                'drift_y_sigma_deg_h')
        tr = self.trace
        if tr is None or len(tr.t) == 0:
            return dict.fromkeys(keys, math.nan)
        heading = float(tr.heading[-1, 0])
        error = float(tr.error[-1, 0])
        estimated = math.isfinite(heading)
        return dict(
            time_s=float(tr.t[-1]),
            heading_deg=math.degrees(heading) if estimated else math.nan,
            truth_deg=math.degrees(heading - error) % 360.0 if math.isfinite(error) else math.nan,
            error_deg=math.degrees(error),
            sigma_deg=math.degrees(float(tr.sigma[-1, 0])) if estimated else math.nan,
            time_to_bound_s=float(tr.time_to(BOUND_DEG * DEG)[0]),
            time_aligned_s=math.nan if tr.time_aligned is None else float(tr.time_aligned),
            drift_x_deg_h=float(tr.drift[-1, 0, 0]) / DEG_PER_H,
            drift_y_deg_h=float(tr.drift[-1, 0, 1]) / DEG_PER_H,
            drift_x_sigma_deg_h=float(tr.drift_sigma[-1, 0, 0]) / DEG_PER_H,
            drift_y_sigma_deg_h=float(tr.drift_sigma[-1, 0, 1]) / DEG_PER_H,
        )


def estimator_label(p: AlignmentParams, method: str) -> str:
    """The name the estimator of ``method`` reports (``kalman`` carries its variant)."""
    return estimator_class(method).label(p)


def check_step(streams: BagStreams, p: AlignmentParams) -> None:
    """Raise BagError unless the bag's samples are ``step_s`` apart (the Kalman models are
    discretised at ``step_s``)."""
    step = streams.step_s()
    if len(streams) > 1 and abs(step - p.step_s) > STEP_TOLERANCE * p.step_s:
        raise BagError(f'{streams.path}: the samples are {step:g} s apart but step_s = '
                       f'{p.step_s:g} s; give a --params-file with step_s: {step:g}')


def run_methods(streams: BagStreams, p: AlignmentParams, methods, progress: bool = False) -> list:
    """Run each method over ``streams``; return their :class:`MethodResult`.

    Progress is reported for every method with ``progress``, else for long bags only.
    When the bag holds the alignment node's live output, it is the last result
    (``alignment_node``).
    """
    results = []
    for method in methods:
        schedule = bag_schedule(p, method, streams)
        label = estimator_label(p, method)
        trace = None
        start = time.perf_counter()
        if not schedule.problem:
            estimator = make_estimator(schedule.params, 1, method)
            trace = run_over_samples(estimator, streams, schedule.samples, progress=Progress(
                f'running {label}', 0 if progress else PROGRESS_MIN_SAMPLES))
        results.append(MethodResult(label, schedule, trace, time.perf_counter() - start))
    live = live_trace(streams, p)
    if live is not None:
        results.append(MethodResult(LIVE_LABEL, Schedule(p, len(streams), note=(
            f'what the alignment node published live ({streams.topics["live_heading"]})')),
            live, 0.0))
    return results


# ---------------------------------------------------------------- report
LARGE = 1e4        # numbers this large are printed with 3 significant digits


def _fmt(value: float, spec: str, width: int) -> str:
    """``value`` formatted with ``spec`` (``.3g`` if huge) right-aligned in ``width``;
    '-' if not finite."""
    if not math.isfinite(value):
        return f'{"-":>{width}}'
    return f'{format(value, ".3g" if abs(value) >= LARGE else spec):>{width}}'


def _pm(value: float, sigma: float) -> str:
    """``value ± sigma`` in 16 characters ('-' without a value, no sigma if unknown)."""
    if not math.isfinite(value):
        return f'{"-":>16}'
    if not math.isfinite(sigma):
        return f'{_fmt(value, ".3f", 7)}{"":9}'
    return f'{_fmt(value, ".3f", 7)} ± {_fmt(sigma, ".3f", 6).strip():<6}'


def describe_bag(streams: BagStreams, p: AlignmentParams) -> list[str]:
    """Lines saying what the bag holds: samples, span, turns and the truth."""
    e = streams.elapsed
    lines = [f'bag {streams.path}: {len(streams)} samples over {e[-1]:.1f} s '
             f'(step {streams.step_s():g} s, topics {", ".join(sorted(streams.topics.values()))})']
    spans = [f'{e[max(a - 1, 0)]:.1f}-{e[b - 1]:.1f} s' for a, b in turns(streams, p)]
    lines.append(f'turns: {", ".join(spans) if spans else "none"}')
    dropped = [f'{n} {what}' for n, what in ((streams.unmatched, 'unmatched'),
                                             (streams.rejected, 'rejected'),
                                             (streams.ignored, 'after a backward stamp'))
               if n]
    if dropped:
        lines.append(f'left out: {", ".join(dropped)} sensor messages')
    if streams.truth_heading is None:
        lines.append('truth: none in the bag (no error column)')
    return lines


def truth_drift_deg_h(streams: BagStreams) -> tuple[float, float]:
    """The mean true x/y drift over the bag [deg/h] (nan without truth)."""
    if streams.truth_drift is None:
        return math.nan, math.nan
    mean = np.nanmean(streams.truth_drift[:, :2], axis=0) / DEG_PER_H
    return float(mean[0]), float(mean[1])


def table(streams: BagStreams, results) -> str:
    """The report: one row per method, then the truth's drifts and the notes."""
    head = (f'{"method":20} {"heading":>9} {"truth":>9} {"error":>8} {"sigma":>7} {"at":>7} '
            f'{"|err|<=0.1":>10} {"sigma<=0.1":>10}  {"drift x ± sigma":>16}  {"drift y ± sigma":>16}')
    units = (f'{"":20} {"[deg]":>9} {"[deg]":>9} {"[deg]":>8} {"[deg]":>7} {"[s]":>7} '
             f'{"from [s]":>10} {"from [s]":>10}  {"[deg/h]":>16}  {"[deg/h]":>16}')
    rows = [head, units]
    notes = []
    for r in results:
        f = r.final()
        rows.append(f'{r.label:20} {_fmt(f["heading_deg"], ".3f", 9)} {_fmt(f["truth_deg"], ".3f", 9)} '
                    f'{_fmt(f["error_deg"], "+.3f", 8)} {_fmt(f["sigma_deg"], ".3f", 7)} '
                    f'{_fmt(f["time_s"], ".1f", 7)} {_fmt(f["time_to_bound_s"], ".1f", 10)} '
                    f'{_fmt(f["time_aligned_s"], ".1f", 10)}  '
                    f'{_pm(f["drift_x_deg_h"], f["drift_x_sigma_deg_h"])}  '
                    f'{_pm(f["drift_y_deg_h"], f["drift_y_sigma_deg_h"])}')
        why = r.schedule.problem or r.schedule.note
        if r.trace is not None and not math.isfinite(f['heading_deg']):
            why = '; '.join(filter(None, [why, 'no estimate yet at the last sample']))
        if why:
            notes.append(f'  {r.label}: {why}')
    tx, ty = truth_drift_deg_h(streams)
    if math.isfinite(tx):
        rows.append(f'{"truth (bag mean)":20} {"":9} {"":9} {"":8} {"":7} {"":7} {"":10} {"":10}  '
                    f'{tx:7.3f}{"":9}  {ty:7.3f}')
    if notes:
        rows += ['', 'notes:'] + notes
    return '\n'.join(row.rstrip() for row in rows)


# ---------------------------------------------------------------- CSV
def write_csv(out: Path, streams: BagStreams, results) -> list[Path]:
    """Write ``inputs.csv``, ``<method>.csv`` per method and ``summary.csv``; return the paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    e, t = streams.elapsed, streams.t
    inputs = {'t_s': e, 'stamp_s': t,
              'tilt_x_rad': streams.tilt[:, 0], 'tilt_y_rad': streams.tilt[:, 1],
              'velocity_x_m_s': streams.velocity[:, 0], 'velocity_y_m_s': streams.velocity[:, 1],
              'gimbal_angle_rad': streams.gimbal_angle, 'gimbal_rate_rad_s': streams.gimbal_rate}
    if streams.truth_heading is not None:
        inputs['truth_heading_deg'] = np.degrees(streams.truth_heading)
    if streams.truth_drift is not None:
        for i, axis in enumerate('xyz'):
            inputs[f'truth_drift_{axis}_deg_h'] = streams.truth_drift[:, i] / DEG_PER_H
    paths.append(_columns(out / 'inputs.csv', inputs))
    for r in results:
        tr = r.trace
        if tr is None:
            continue
        paths.append(_columns(out / f'{r.label}.csv', {
            't_s': tr.t, 'heading_deg': np.degrees(tr.heading[:, 0]) % 360.0,
            'sigma_deg': np.degrees(tr.sigma[:, 0]), 'error_deg': np.degrees(tr.error[:, 0]),
            'drift_x_deg_h': tr.drift[:, 0, 0] / DEG_PER_H, 'drift_y_deg_h': tr.drift[:, 0, 1] / DEG_PER_H,
            'drift_x_sigma_deg_h': tr.drift_sigma[:, 0, 0] / DEG_PER_H,
            'drift_y_sigma_deg_h': tr.drift_sigma[:, 0, 1] / DEG_PER_H,
            'phase': tr.extra['phase']}))
    summary = out / 'summary.csv'
    with open(summary, 'w', newline='') as fh:
        writer = csv.writer(fh)
        keys = list(MethodResult('', None, None, 0.0).final())
        writer.writerow(['method', *keys, 'note', 'problem'])
        for r in results:
            f = r.final()
            writer.writerow([r.label, *(repr(f[k]) for k in keys), r.schedule.note, r.schedule.problem])
    paths.append(summary)
    return paths


def _columns(path: Path, columns: dict) -> Path:
    with open(path, 'w', newline='') as fh:
        writer = csv.writer(fh)
        writer.writerow(list(columns))
        for row in zip(*columns.values()):
            writer.writerow([v if isinstance(v, str) else repr(float(v)) for v in row])
    return path
