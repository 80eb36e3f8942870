"""``analyze``: run the alignment estimators over a recorded bag and report.

Reads ``platform/tilt``, ``platform/integrator_velocity`` and ``platform/gimbal`` (any
namespace) from a rosbag2 bag with rosbags, matches them by header stamp as the
alignment node does, and feeds them to the chosen estimators of
:mod:`gyrocompass_ros.core.estimators` (the same code the node runs).  With
``sim/truth/heading`` and ``sim/truth/gyro_drift`` in the bag, every estimate is
compared with the truth.  Prints one row per method: the final heading, the truth, the
error and the heading sigma, from when the error stays within 0.1 deg and the sigma
is below ``aligned_sigma_deg``, and the drift estimates with their sigmas; writes PNG
plots (heading error with +-sigma and +-3 sigma, the platform's tilt, integrator
outputs and gimbal angle with the turn marked, drift estimates against the truth)
and, with ``--csv``, the time series.

A bag cannot be told to turn: each method follows the recorded turn (see
:func:`gyrocompass_ros.analysis.replay.bag_replay.bag_schedule` for how the schedules fit it).

Bad input -- a missing path, a truncated or corrupt bag, a bag file or params file that
is not a regular file (a FIFO would block), a bag without the sensor topics, a params
file that is refused -- is one line on stderr and exit status 1.  Where the bag's
``metadata.yaml`` disagrees with its data files (counts, topics, times), a warning line
on stderr says so; the analysis uses the data.

    analyze bags/paper_double
    analyze bags/paper_two_position --method kalman_two_position double --csv --out /tmp/a
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...bag import BagError, require_regular_file
from ...core.estimators import estimator_class, make_estimator
from ...core.params import KALMAN_VARIANTS, METHODS, AlignmentParams
from ...core.procedure import Trace
from ...core.schema import load_yaml
from ...core.units import DEG, DEG_PER_H
from .bag_replay import STEP_TOLERANCE, BagStreams, Schedule, bag_schedule, live_trace, \
    read_streams, run_over_samples, turns

PROG = 'analyze'
BOUND_DEG = 0.1                  # the paper's accuracy goal
PROGRESS_MIN_MESSAGES = 50_000   # work this long reports progress without --progress
PROGRESS_MIN_SAMPLES = 20_000
DESCRIPTION = 'Run the alignment estimators over a recorded bag and report.'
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


# ---------------------------------------------------------------- command line
def parse_args(argv):
    ap = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION,
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog='\n\n'.join(__doc__.split('\n\n')[-2:]))
    ap.add_argument('bag', help='bag directory or .mcap file')
    ap.add_argument('--method', nargs='+', choices=('all', *METHODS), default=['all'],
                    help='estimators to run (default: all)')
    ap.add_argument('--kalman-variant', choices=KALMAN_VARIANTS,
                    help="model of the one-position kalman method (default: the params file's, "
                    'else consistent)')
    ap.add_argument('--params-file', help='ROS params YAML with the alignment parameters '
                    '(default: the schema defaults, the paper case of config/paper.yaml)')
    ap.add_argument('--namespace', help='use the topics of this namespace (when the bag has several)')
    ap.add_argument('--out', type=Path, help='output directory (default: out/analyze/<bag name>)')
    ap.add_argument('--csv', action='store_true', help='write the time series as CSV')
    ap.add_argument('--no-plots', action='store_true', help='write no PNG plots')
    ap.add_argument('--imu-topic', help='a bag of a strapdown IMU: the sensor_msgs/Imu topic to use (when it '
                    'has several)')
    ap.add_argument('--latitude-deg', type=float,
                    help='a bag of a strapdown IMU: the site latitude (required there)')
    ap.add_argument('--json', action='store_true',
                    help='print one JSON object (a methods map of heading_deg, sigma_deg, aligned) '
                    'instead of the table')
    ap.add_argument('--progress', action='store_true',
                    help=f'report progress on stderr (default: only for bags over {PROGRESS_MIN_MESSAGES} '
                    'messages)')
    return ap.parse_args(argv)


def load_params(args) -> AlignmentParams:
    """The alignment parameters of the params file (node ``alignment``) and the options."""
    if args.params_file:
        require_regular_file(Path(args.params_file), 'a params file')     # a FIFO would block
    values = load_yaml(args.params_file, 'alignment') if args.params_file else {}
    if args.kalman_variant:
        values = {**values, 'kalman_variant': args.kalman_variant}
    return AlignmentParams.from_mapping(values, unknown='ignore')


def json_methods(results, p: AlignmentParams) -> dict:
    """``{label: {heading_deg, sigma_deg, aligned, ...}}`` of the final values (``--json``);
    aligned: sigma below ``aligned_sigma_deg`` (null heading before an estimate exists)."""
    out = {}
    for r in results:
        f = r.final()
        fin = lambda v: None if not math.isfinite(v) else float(v)     # noqa: E731
        out[r.label] = dict(heading_deg=fin(f['heading_deg']), sigma_deg=fin(f['sigma_deg']),
                            aligned=bool(math.isfinite(f['sigma_deg'])
                                         and f['sigma_deg'] < p.aligned_sigma_deg),
                            error_deg=fin(f['error_deg']), time_aligned_s=fin(f['time_aligned_s']))
    return out


def one_line(exc: Exception) -> str:
    """An exception's message on one line (YAML and reader errors span several)."""
    return ' '.join(str(exc).split())


def main(argv=None) -> int:
    """Analyse a bag; 0 on success, 1 on bad input (one line on stderr), 2 on bad usage."""
    args = parse_args(argv)
    from . import strapdown_analyze
    try:
        strapdown = strapdown_analyze.has_imu(args.bag)
    except BagError:
        strapdown = False                     # the platform path says what is wrong with the bag
    if strapdown or args.imu_topic:
        return strapdown_analyze.main(args, PROG)
    methods = METHODS if 'all' in args.method else tuple(dict.fromkeys(args.method))
    try:
        p = load_params(args)
    except BagError as exc:                  # not a regular file
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:     # ParameterError, YAML errors
        print(f'{PROG}: {args.params_file}: {one_line(exc)}', file=sys.stderr)
        return 1
    try:
        start = time.perf_counter()
        streams = read_streams(args.bag, args.namespace, progress=Progress(
            'reading', 0 if args.progress else PROGRESS_MIN_MESSAGES))
        check_step(streams, p)
        results = run_methods(streams, p, methods, progress=args.progress)
        wall = time.perf_counter() - start
    except BagError as exc:
        print(f'{PROG}: {one_line(exc)}', file=sys.stderr)
        return 1
    for warning in streams.warnings:
        print(f'{PROG}: warning: {warning}', file=sys.stderr)
    if args.json:
        print(json.dumps({'bag': str(streams.path), 'methods': json_methods(results, p)}, indent=2))
        return 0
    print('\n'.join(describe_bag(streams, p)))
    print()
    print(table(streams, results))
    print(f'\nanalysed in {wall:.2f} s ({", ".join(f"{r.label} {r.wall_s:.2f} s" for r in results)})')
    out = args.out or Path('out') / 'analyze' / Path(args.bag).name
    try:
        written = []
        if args.csv:
            written += write_csv(out, streams, results)
        if not args.no_plots:
            from .analyze_plots import plot_all     # matplotlib only when plotting
            written += plot_all(out, streams, results, p)
    except OSError as exc:
        print(f'{PROG}: cannot write to {out}: {one_line(exc)}', file=sys.stderr)
        return 1
    if written:
        print(f'wrote {", ".join(str(w) for w in written)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
