"""Accuracy of the azimuth estimators beside the limit, over random headings and swing phases.

    python bench/bench_accuracy.py [-n 1000] [--seed 0] [--out docs/accuracy] [--no-indexing-table]

Per method (double gyrocompassing with the paper's window mean, with the fitted loop
response, the two-position Kalman filter, and the multi-position one: five turns, 180 s
apart) prints p95 / RMS |error| at 2, 5 and 15 min over N runs (random heading, noise,
indexing error and swing phase per run), the estimator's NEES, and the limit of its own
schedule -- the optimal linear filter of the scenario (``core.limit.scenario_sigma``: the
azimuth drift unknown, the rotations linearised about the levelling from the initial
tilt, RMS over headings) -- with the ratios p95 / (1.96 sigma_limit) and RMS /
sigma_limit; then the 15-min figures of the two Kalman schedules against the indexing
error (1', 3.5', 10') beside their limits.  Writes ``error_vs_time.png`` (RMS and p95
vs time, the limit curves) to ``--out``.  Asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gyrocompass_ros.analysis.montecarlo import stats  # noqa: E402
from gyrocompass_ros.analysis.montecarlo.accuracy import run_study  # noqa: E402
from gyrocompass_ros.core import limit  # noqa: E402
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams  # noqa: E402
from gyrocompass_ros.core.units import DEG  # noqa: E402

TIMES = (120.0, 300.0, 600.0, 900.0)
P95 = 1.96
MULTI = dict(index_count=5, index_period_s=180.0)


def methods_for(base: AlignmentParams) -> dict:
    """label -> (AlignmentParams, method, the overrides that make it) of the compared methods."""
    return {
        'double window': (base.replace(method='double', double_estimate='window'), 'double', {}),
        'double fit': (base.replace(method='double', double_estimate='fit'), 'double', {}),
        'kalman_two_position': (base, 'kalman_two_position', {}),
        'multi-position': (base.replace(**MULTI), 'kalman_two_position', MULTI),
    }


def limit_of(ap: AlignmentParams, method: str, overrides: dict, known_motion: bool = False, **kw):
    """The scenario's limit (t, sigma) for the method's schedule; kw: the scenario's fields.

    ``known_motion``: the platform's azimuth motion known (no azimuth-drift state), a bound
    below any method; without, the limit of the Kalman filters' model, which a method that
    takes the platform's mean azimuth as held by its loop (double) may beat.
    """
    if known_motion:
        pp = PlatformParams.from_mapping(kw, unknown='ignore')
        tilt = (pp.initial_tilt_x_deg * DEG, pp.initial_tilt_y_deg * DEG)
        return limit.sigma_over_headings(ap, limit.method_turns(ap, method), 900.0, initial_tilt_rad=tilt)
    return limit.scenario_sigma({**overrides, **kw}, limit.method_turns(ap, method), 900.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('-n', '--runs', type=int, default=1000)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', default='docs/accuracy')
    ap.add_argument('--no-indexing-table', action='store_true',
                    help='skip the runs against the indexing error')
    args = ap.parse_args(argv)
    base = AlignmentParams()
    methods = methods_for(base)
    t0 = time.perf_counter()
    res = run_study(PlatformParams(), {k: v[:2] for k, v in methods.items()}, n=args.runs, seed=args.seed,
                    duration_s=900.0, every=10)
    print(f'{args.runs} runs per method (random heading, noise, indexing error, swing phase; '
          f'seed {args.seed}), '
          f'{time.perf_counter() - t0:.1f} s')
    limits = {label: limit_of(*v) for label, v in methods.items()}
    known = {label: limit_of(*v, known_motion=True) for label, v in methods.items()}
    lo, hi = stats.nees_bounds(args.runs)
    print(f"\n{'method':22s} {'t [s]':>6s} {'p95 [deg]':>10s} {'RMS [deg]':>10s} {'NEES':>6s} "
          f"{'limit sigma':>12s} {'p95/1.96sig':>12s} {'RMS/sig':>8s} {'known-motion sig':>17s} "
          f"{'RMS/sig':>8s}")
    print(f"  (limit: the scenario's for the schedule, azimuth drift unknown as the Kalman filters model it; "
          f'known motion: a bound below every method; NEES bounds [{lo:.2f}, {hi:.2f}])')
    for label, st in res.items():
        tl, sl = limits[label]
        tk, sk = known[label]
        for t in TIMES:
            a = st.at(t)
            s = limit.sigma_at(tl, sl, t) / DEG
            k = limit.sigma_at(tk, sk, t) / DEG
            p95 = a['p95_deg']
            print(f"{label:22s} {t:6g} {p95:10.4f} {a['rms_deg']:10.4f} {a['nees']:6.2f} {s:12.4f} "
                  f"{p95 / (P95 * s):12.2f} {a['rms_deg'] / s:8.2f} {k:17.4f} {a['rms_deg'] / k:8.2f}")
    if not args.no_indexing_table:
        indexing_table(args.runs, args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f'\nwrote {plot(res, limits, out / "error_vs_time.png")}')
    return 0


def indexing_table(n: int, seed: int) -> None:
    """The Kalman schedules' 15-min p95 / RMS against the indexing error, beside their limits."""
    print("\n15 min vs the indexing error (runs as above; limit: the scenario's)")
    print(f"{'indexing error':>15s} {'method':>20s} {'p95 [deg]':>10s} {'RMS [deg]':>10s} {'NEES':>6s} "
          f"{'limit sigma':>12s} {'RMS/sig':>8s}")
    for arcmin in (1.0, 3.5, 10.0):
        err = {'indexing_error_arcmin': arcmin}
        base = AlignmentParams(**err)
        kalman = ('kalman_two_position', 'multi-position')
        chosen = {k: v for k, v in methods_for(base).items() if k in kalman}
        res = run_study(PlatformParams(**err), {k: v[:2] for k, v in chosen.items()}, n=n, seed=seed,
                        duration_s=900.0, every=60)
        for label, (ap, method, overrides) in chosen.items():
            a = res[label].at(900.0)
            tl, sl = limit_of(ap, method, overrides, **err)
            s = limit.sigma_at(tl, sl, 900.0) / DEG
            print(f"{arcmin:>14g}' {label:>20s} {a['p95_deg']:10.4f} {a['rms_deg']:10.4f} {a['nees']:6.2f} "
                  f"{s:12.4f} {a['rms_deg'] / s:8.2f}", flush=True)


def plot(res, limits, path: Path) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.5, 5.5))
    colours = {'double window': 'tab:red', 'double fit': 'tab:blue', 'kalman_two_position': 'tab:green',
               'multi-position': 'tab:orange'}
    for label, st in res.items():
        e = stats.error_percentiles(st.error)
        c = colours[label]
        marker = 'o' if np.isfinite(e['rms']).sum() < 10 else None
        ax.semilogy(st.t, e['p95'] / DEG, '-', color=c, marker=marker, label=f'{label}: p95')
        ax.semilogy(st.t, e['rms'] / DEG, ':', color=c, marker=marker, label=f'{label}: RMS')
    for label, sched in (('double fit', 'turn at 540 s'), ('kalman_two_position', 'turn at 40 s'),
                         ('multi-position', '5 turns from 40 s, 180 s apart')):
        t, s = limits[label]
        ax.semilogy(t, s / DEG, '--', color=colours[label], lw=1, label=f'limit sigma, {sched}')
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
