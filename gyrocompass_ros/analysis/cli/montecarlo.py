"""``montecarlo``: many alignments per method and parameter point, on every core or a cluster.

Runs N alignments of each method over the batched platform model (the same model and
estimators as the nodes use, through ``core.procedure.run_alignment``), with each run's
vehicle heading and swing phase uniform and its random drift, noise and indexing error
from its own seed; ``--sweep NAME=V1,V2,...`` (or ``START:STOP:STEP``; several make a
grid) repeats that at every point of a parameter grid.  The runs go in seeded chunks
(``analysis.montecarlo.study``) whose statistics are reduced as they arrive and written to
the output directory, so an interrupted study resumes where it stopped and the outputs do not
depend on the engine: this machine's cores (default) or a Dask cluster (``--scheduler``).
Reports per point and method the 50th/95th percentile and max heading error at the
report times, the time to 0.1 deg, the NEES with its chi-square bounds and the share of
runs within 3 sigma; writes ``summary.json``, ``table.csv``/``table.parquet``,
``timeseries.csv`` and plots.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from ...core.params import METHODS
from ...core.strapdown.params import STRAPDOWN_METHODS
from ...core.schema import ParameterError, load_yaml
from ..montecarlo.engines import EngineError, make_engine
from ..montecarlo.study import DEFAULT_REPORT_TIMES, StudyError, StudySpec, run_study
from ..montecarlo.sweep import SweepError

REPORT_TIMES = DEFAULT_REPORT_TIMES


def load_limit(text: str):
    """``MODULE:FUNCTION`` -> the callable ``limit(params, method, t_s) -> sigma [deg] or None``."""
    mod, _, attr = text.partition(':')
    try:
        fn = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise StudyError(f'--limit {text}: cannot load ({err})') from None
    if not callable(fn):
        raise StudyError(f'--limit {text}: not callable')
    return fn


def _t(v) -> str:
    return 'never' if v is None else f'{v:g} s'


def format_summary(summary: dict) -> str:
    lines = []
    for point in summary['points']:
        if point['params']:
            lines.append('== ' + ', '.join(f'{k}={v}' for k, v in point['params'].items()))
        for method, s in point['methods'].items():
            lines.append(f"{method}: {s['runs']} runs; p95 error first within 0.1 deg at "
                         f"{_t(s['p95_within_0.1deg_from_s'])}; 95% of runs stay within 0.1 deg "
                         f'to the end from '
                         f"{_t(s['time_to_0.1deg_p95_s'])}")
            lo, hi = s['nees_bounds_95']
            for t, a in s['at'].items():
                nees = '-' if a['nees'] is None else \
                    f"{a['nees']:.2f} ({'in' if a['nees_inside'] else 'OUT of'} [{lo:.2f}, {hi:.2f}])"
                num = lambda v: '  inf ' if v is None else f'{v:.4f}'    # noqa: E731
                lines.append(f"  t={t:>4s} s  p50 {num(a['p50_deg'])}  p95 {num(a['p95_deg'])}  "
                             f"max {num(a['max_deg'])}  rms {num(a['rms_deg'])} deg  "
                             f"within 3 sigma {100 * a['within_3sigma']:.1f}%  NEES {nees}")
    return '\n'.join(lines)


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(',') if v.strip())
    except ValueError:
        raise StudyError(f"--at '{text}': expected comma-separated seconds") from None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='montecarlo', description=__doc__.splitlines()[0])
    ap.add_argument('-n', '--runs', type=int, default=1000, help='runs per point and method')
    ap.add_argument('--methods', default='double,kalman_two_position,kalman,single',
                    help=f'comma-separated, of {", ".join(METHODS + STRAPDOWN_METHODS)} (the strapdown '
                    'ones with a strapdown params file, e.g. config/strapdown_navigation.yaml)')
    ap.add_argument('--sweep', action='append', default=[], metavar='NAME=VALUES',
                    help='sweep a PlatformParams/AlignmentParams field: NAME=V1,V2,... or '
                         'NAME=START:STOP:STEP (inclusive); several --sweep make a grid')
    ap.add_argument('--at', default=','.join(f'{t:g}' for t in REPORT_TIMES), help='report times [s]')
    ap.add_argument('--duration', type=float, default=900.0, help='sim seconds per run')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--chunk', '--block', type=int, default=500, dest='chunk',
                    help='runs per chunk (stepped at once in one process; the unit of resume)')
    ap.add_argument('--every', type=int, default=10, help='record every N steps')
    ap.add_argument('--params-file', help='ROS params YAML (default: the paper case)')
    ap.add_argument('--out', default='out/montecarlo', help='output directory (a study there is resumed)')
    ap.add_argument('--fresh', action='store_true', help='discard the chunks of a study already in --out')
    ap.add_argument('--scheduler', help='Dask scheduler tcp://HOST:8786, or local:N for a LocalCluster of N '
                                        'workers (default: this machine, every core)')
    ap.add_argument('--workers', type=int, help='local engine: worker processes (default: every core)')
    ap.add_argument('--limit', metavar='MODULE:FUNCTION',
                    help='covariance limit to plot beside p95: '
                    'limit(params, method, t_s) -> sigma [deg] or None')
    ap.add_argument('--no-plots', action='store_true')
    ap.add_argument('--no-progress', action='store_true')
    ap.add_argument('--draw-biases', action='store_true',
                    help="draw each run's systematic drifts and accelerometer bias from the "
                    "estimators' priors")
    args = ap.parse_args(argv)
    try:
        methods = tuple(m.strip() for m in args.methods.split(',') if m.strip())
        spec = StudySpec(runs=args.runs, methods=methods, duration_s=args.duration, seed=args.seed,
                         chunk=args.chunk, every=args.every,
                         params=load_yaml(args.params_file) if args.params_file else {},
                         sweep=tuple(args.sweep), draw_biases=args.draw_biases, report_times=_floats(args.at))
        spec.check()
        spec.grid()                                   # every grid point validated before anything runs
        limit = load_limit(args.limit) if args.limit else None
        engine = make_engine(args.scheduler, args.workers)
        summary = run_study(spec, Path(args.out), engine, progress=not args.no_progress, limit=limit,
                            plots=not args.no_plots, fresh=args.fresh)
    except (OSError, ParameterError, SweepError, StudyError, EngineError) as err:
        print(f'montecarlo: {err}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f'montecarlo: interrupted; the finished chunks are in {args.out}/chunks, '
              f'the same command resumes', file=sys.stderr)
        return 130
    print(format_summary(summary))
    t = summary['timing']
    print(f"{t['engine']}: {t['chunks_run']} chunks run, {t['chunks_resumed']} resumed, "
          f"{t['wall_s']:.1f} s wall")
    print(f'results in {args.out}/ (summary.json, table.csv, table.parquet, timeseries.csv'
          + (', runs.csv' if not spec.sweep else '') + (', plots)' if not args.no_plots else ')'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
