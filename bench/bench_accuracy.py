"""Accuracy of the azimuth estimators beside the limit, over random headings and swing phases.

    python bench/bench_accuracy.py [-n 1000] [--seed 0] [--out docs/accuracy]

Per method (double gyrocompassing with the paper's window mean, with the fitted loop
response, and the two-position Kalman filter as it is) prints p95 / RMS |error| at 2, 5
and 15 min over N runs (random heading, noise, indexing error and swing phase per
run), the estimator's NEES, and the limit of its own schedule (the optimal linear
filter, ``core.limit``) with the ratios p95 / (1.96 sigma_limit) and RMS / sigma_limit;
then how the limit at 15 min scales with the indexing error.  Writes
``error_vs_time.png`` (RMS and p95 vs time, the limit curves) to ``--out``.  Asserts
nothing.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gyrocompass_ros.analysis import stats  # noqa: E402
from gyrocompass_ros.analysis.accuracy import run_study  # noqa: E402
from gyrocompass_ros.core import limit  # noqa: E402
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams  # noqa: E402
from gyrocompass_ros.core.units import DEG  # noqa: E402

TIMES = (120.0, 300.0, 900.0)
P95 = 1.96


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('-n', '--runs', type=int, default=1000)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', default='docs/accuracy')
    args = ap.parse_args(argv)
    base = AlignmentParams()
    methods = {
        'double window': (base.replace(method='double', double_estimate='window'), 'double',
                          [base.position1_time_s]),
        'double fit': (base.replace(method='double', double_estimate='fit'), 'double',
                       [base.position1_time_s]),
        'kalman_two_position': (base, 'kalman_two_position', [base.index_time_s]),
    }
    t0 = time.perf_counter()
    res = run_study(PlatformParams(), {k: v[:2] for k, v in methods.items()}, n=args.runs, seed=args.seed,
                    duration_s=900.0, every=10)
    print(f'{args.runs} runs per method (random heading, noise, indexing error, swing phase; '
          f'seed {args.seed}), '
          f'{time.perf_counter() - t0:.1f} s')
    limits = {}
    for label, (_, _, turns) in methods.items():
        limits[label] = {ix: limit.heading_sigma(base, turns, 900.0, indexing=ix) for ix in (True, False)}
    lo, hi = stats.nees_bounds(args.runs)
    print(f"\n{'method':22s} {'t [s]':>6s} {'p95 [deg]':>10s} {'RMS [deg]':>10s} {'NEES':>6s} "
          f"{'limit sigma':>12s} {'p95/1.96sig':>12s} {'RMS/sig':>8s}   "
          f'(limit: its schedule, with indexing error; '
          f'NEES bounds [{lo:.2f}, {hi:.2f}])')
    for label, st in res.items():
        tl, sl = limits[label][True]
        for t in TIMES:
            a = st.at(t)
            s = limit.sigma_at(tl, sl, t) / DEG
            p95 = a['p95_deg']
            print(f"{label:22s} {t:6g} {p95:10.4f} {a['rms_deg']:10.4f} {a['nees']:6.2f} {s:12.4f} "
                  f"{p95 / (P95 * s):12.2f} {a['rms_deg'] / s:8.2f}")
    print('\nlimit sigma at 15 min [deg] vs the indexing error (turns: schedule)')
    scheds = {'40': [40.0], '540': [540.0], '40,200,400,600': [40.0, 200.0, 400.0, 600.0]}
    print(f"{'indexing error':>16s}" + ''.join(f'{k:>18s}' for k in scheds))
    for arcmin in (0.0, 1.0, 3.5, 10.0):
        p = base.replace(indexing_error_arcmin=arcmin)
        print(f"{arcmin:>15g}'" + ''.join(f'{limit.heading_sigma(p, v, 900.0)[1][-1] / DEG:18.4f}'
                                          for v in scheds.values()))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f'\nwrote {plot(res, limits, out / "error_vs_time.png")}')
    return 0


def plot(res, limits, path: Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.5, 5.5))
    colours = {'double window': 'tab:red', 'double fit': 'tab:blue', 'kalman_two_position': 'tab:green'}
    for label, st in res.items():
        e = stats.error_percentiles(st.error)
        c = colours[label]
        marker = 'o' if np.isfinite(e['rms']).sum() < 10 else None
        ax.semilogy(st.t, e['p95'] / DEG, '-', color=c, marker=marker, label=f'{label}: p95')
        ax.semilogy(st.t, e['rms'] / DEG, ':', color=c, marker=marker, label=f'{label}: RMS')
    for label, sched, c in (('double fit', 'turn at 540 s', 'tab:purple'),
                            ('kalman_two_position', 'turn at 40 s', 'k')):
        t, s = limits[label][True]
        ax.semilogy(t, P95 * s / DEG, '--', color=c, lw=1,
                    label=f'limit, {sched}: 1.96 sigma (indexing error included)')
        t, s = limits[label][False]
        ax.semilogy(t, P95 * s / DEG, '-.', color=c, lw=0.8,
                    label=f'limit, {sched}: 1.96 sigma, no indexing error')
    ax.axhline(0.1, color='k', lw=0.8, ls=':')
    ax.set_ylim(5e-3, 1.0)
    ax.set_xlim(0, 900)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('|heading error| [deg]')
    runs = res[next(iter(res))].error.shape[1]
    ax.set_title(f'Heading error over {runs} random headings and swing phases, paper case')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7, loc='upper center', ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == '__main__':
    sys.exit(main())
