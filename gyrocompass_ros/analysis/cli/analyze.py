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
import json
import math
import sys
import time
from pathlib import Path

from ...bag import BagError, require_regular_file
from ...core.params import KALMAN_VARIANTS, METHODS, AlignmentParams
from ...core.schema import load_yaml
from ..replay.analyze import PROG, Progress, check_step, describe_bag, run_methods, table, write_csv
from ..replay.bag_replay import read_streams

DESCRIPTION = 'Run the alignment estimators over a recorded bag and report.'
PROGRESS_MIN_MESSAGES = 50_000   # work this long reports progress without --progress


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
    from ..replay import strapdown_analyze as sd
    try:
        strapdown = sd.has_imu(args.bag)
    except BagError:
        strapdown = False                     # the platform path says what is wrong with the bag
    if strapdown or args.imu_topic:
        return strapdown_main(args, PROG)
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
            from ..replay.analyze_plots import plot_all     # matplotlib only when plotting
            written += plot_all(out, streams, results, p)
    except OSError as exc:
        print(f'{PROG}: cannot write to {out}: {one_line(exc)}', file=sys.stderr)
        return 1
    if written:
        print(f'wrote {", ".join(str(w) for w in written)}')
    return 0


def strapdown_main(args, prog: str = PROG) -> int:
    """The strapdown branch of ``analyze`` (a bag of ``sensor_msgs/Imu``; ``args`` from its parser)."""
    from ..replay import strapdown_analyze as sd
    if args.latitude_deg is None:
        print(f'{prog}: {args.bag} holds IMU readings: --latitude-deg is required', file=sys.stderr)
        return 2
    try:
        rec = sd.read_imu(args.bag, args.imu_topic)
        ap = sd.params_for(rec, args.params_file, args.latitude_deg)
        results = sd.run_methods(rec, ap)
        allan_result = sd.allan(rec) if rec.t[-1] - rec.t[0] >= 20.0 else None
    except (BagError, OSError, ValueError) as exc:
        print(f'{prog}: {" ".join(str(exc).split())}', file=sys.stderr)
        return 1
    written = []
    out = args.out or Path('out') / 'analyze' / Path(args.bag).name
    if allan_result is not None and not args.no_plots:
        try:
            written.append(sd.plot_allan(out, allan_result))
        except OSError as exc:
            print(f'{prog}: cannot write to {out}: {exc}', file=sys.stderr)
            return 1
    if args.json:
        doc = {'bag': str(rec.path), 'imu_topic': rec.topic, 'readings': int(rec.t.size),
               'rate_hz': rec.rate_hz, 'latitude_deg': ap.latitude_deg, 'rejected': rec.rejected,
               'methods': results}
        if allan_result is not None:
            doc['allan'] = allan_result['figures']
        print(json.dumps(doc, indent=2))
        return 0
    print(sd.report(rec, results, allan_result))
    if written:
        print(f'wrote {", ".join(str(w) for w in written)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
