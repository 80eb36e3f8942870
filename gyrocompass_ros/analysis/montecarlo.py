"""``montecarlo``: many alignments per method, random vehicle headings and noise.

Runs N alignments of each method over the batched platform model (the same model and
estimators as the nodes use, stepped for a block of runs at once), with the vehicle
heading uniform in [0, 360) and every run's random drift, noise and indexing error from
its own seed.  Reports per method the 50th/95th percentile and max heading error vs
time, the 95th-percentile time to 0.1 deg, and the filter's consistency (NEES of the
heading against its chi-square bounds); writes ``summary.json``, ``timeseries.csv``,
``runs.csv`` and PNG plots to the output directory.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.estimators import make_estimator
from ..core.params import DEG, METHODS, AlignmentParams, ParameterError, PlatformParams, load_yaml, subset
from ..core.platform import PlatformModel
from ..core.procedure import run_alignment
from . import stats

BOUND = 0.1 * DEG
REPORT_TIMES = (60.0, 120.0, 300.0, 600.0, 900.0)


@dataclass
class MethodResult:
    """One method over all runs; arrays ``(T, N)``."""
    method: str
    t: np.ndarray
    error: np.ndarray
    sigma: np.ndarray
    heading: np.ndarray          # (N,) true mean vehicle heading [rad]
    time_to_bound: np.ndarray    # (N,) first time after which |error| <= 0.1 deg [s]
    wall_s: float


def scenario(base: PlatformParams, n: int, seed: int, priors: AlignmentParams | None = None) -> list[PlatformParams]:
    """``n`` runs of ``base`` with uniform random headings and their own seeds.

    With ``priors``, each run's systematic errors (x/y drifts, azimuth drift,
    accelerometer bias) are drawn from the estimators' own priors instead of the
    scenario's fixed values, the population a filter's sigma speaks about.
    """
    rng = np.random.default_rng(seed)
    headings = rng.uniform(0.0, 360.0, n)
    seeds = rng.integers(0, 2 ** 31 - 1, n)
    runs = [base.replace(vehicle_heading_deg=float(h), seed=int(s)) for h, s in zip(headings, seeds)]
    if priors is None:
        return runs
    draw = rng.standard_normal((n, 4))
    return [r.replace(drift_x_deg_h=float(d[0] * priors.drift_prior_deg_h),
                      drift_y_deg_h=float(d[1] * priors.drift_prior_deg_h),
                      drift_z_deg_h=float(d[2] * priors.azimuth_drift_deg_h),
                      accel_bias_g=float(d[3] * priors.accel_bias_prior_g)) for r, d in zip(runs, draw)]


def run_methods(methods, runs: list[PlatformParams], ap: AlignmentParams, duration_s: float,
                block: int, every: int, progress) -> list[MethodResult]:
    """All runs of methods that share a turn schedule, ``block`` runs at a time."""
    t0 = time.perf_counter()
    parts = {m: [] for m in methods}
    for start in range(0, len(runs), block):
        chunk = runs[start:start + block]
        traces, _ = run_alignment(PlatformModel(chunk), [make_estimator(ap, len(chunk), m) for m in methods],
                                  duration_s, record_every=every)
        for m, trace in zip(methods, traces):
            parts[m].append(trace)
        progress('+'.join(methods), start + len(chunk), len(runs))
    wall = (time.perf_counter() - t0) / len(methods)
    heading = np.array([r.vehicle_heading_deg for r in runs]) * DEG
    return [MethodResult(
        method=m, t=parts[m][0].t,
        error=np.concatenate([p.error for p in parts[m]], axis=1),
        sigma=np.concatenate([p.sigma for p in parts[m]], axis=1),
        heading=heading,
        time_to_bound=np.concatenate([p.time_to(BOUND) for p in parts[m]]),
        wall_s=wall) for m in methods]


def schedule_groups(methods) -> list[list[str]]:
    """Methods that can share one model run: those that never turn go together."""
    still = [m for m in methods if m in ('kalman', 'single')]
    return ([still] if still else []) + [[m] for m in methods if m not in still]


def summarise(r: MethodResult) -> dict:
    """Figures of one method: error percentiles, time to 0.1 deg, NEES at report times."""
    n = r.error.shape[1]
    lo, hi = stats.nees_bounds(n)
    p95 = stats.error_percentiles(r.error)['p95']
    below = np.flatnonzero(p95 <= BOUND)
    out = {'runs': n, 'wall_s': round(r.wall_s, 2),   # shared model runs: split evenly
           # per run: the time after which |error| stays within 0.1 deg to the end
           'time_to_0.1deg_p95_s': stats.time_to_percentile(r.time_to_bound),
           'time_to_0.1deg_p50_s': stats.time_to_percentile(r.time_to_bound, 50.0),
           # over runs: the first time the 95th-percentile error is within 0.1 deg
           'p95_within_0.1deg_from_s': float(r.t[below[0]]) if below.size else None,
           'nees_bounds_95': [lo, hi], 'at': {}}
    for t in REPORT_TIMES:
        k = int(np.searchsorted(r.t, t - 1e-9))
        if k >= r.t.size:
            continue
        e = stats.error_percentiles(r.error[k])
        valid = np.isfinite(r.error[k])
        nees = float(stats.nees(r.error[k][valid], r.sigma[k][valid])) if valid.all() else None
        out['at'][f'{t:g}'] = {
            'p50_deg': float(e['p50'] / DEG), 'p95_deg': float(e['p95'] / DEG),
            'max_deg': float(e['max'] / DEG), 'rms_deg': float(e['rms'] / DEG),
            'sigma_rms_deg': float(np.sqrt(np.mean(r.sigma[k] ** 2)) / DEG) if valid.all() else None,
            'nees': nees, 'nees_inside': None if nees is None else bool(lo <= nees <= hi)}
    return out


def write_tables(results: list[MethodResult], out: Path) -> None:
    with open(out / 'timeseries.csv', 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['method', 't_s', 'p50_deg', 'p95_deg', 'max_deg', 'rms_deg', 'sigma_rms_deg', 'nees'])
        for r in results:
            e = stats.error_percentiles(r.error)
            sig = np.sqrt(np.mean(r.sigma ** 2, axis=1)) / DEG
            with np.errstate(invalid='ignore'):
                ne = stats.nees(r.error, r.sigma)
            for k, t in enumerate(r.t):
                w.writerow([r.method, f'{t:g}'] + [f'{v:.6g}' for v in (
                    e['p50'][k] / DEG, e['p95'][k] / DEG, e['max'][k] / DEG, e['rms'][k] / DEG, sig[k], ne[k])])
    with open(out / 'runs.csv', 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(['method', 'run', 'heading_deg', 'final_error_deg', 'final_sigma_deg', 'time_to_0.1deg_s'])
        for r in results:
            for i in range(r.heading.size):
                w.writerow([r.method, i, f'{r.heading[i] / DEG:.3f}', f'{r.error[-1, i] / DEG:.6f}',
                            f'{r.sigma[-1, i] / DEG:.6f}', f'{r.time_to_bound[i]:g}'])


def plot(results: list[MethodResult], out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    paths = []
    fig, axes = plt.subplots(len(results), 1, figsize=(9, 3.2 * len(results)), sharex=True, squeeze=False)
    for ax, r in zip(axes[:, 0], results):
        e = stats.error_percentiles(r.error)
        sig = np.sqrt(np.mean(r.sigma ** 2, axis=1))
        style = 'o-' if np.isfinite(e['rms']).sum() < 5 else '-'      # double: one answer at the end
        ax.semilogy(r.t, e['rms'] / DEG, style, label='Monte Carlo RMS error')
        ax.semilogy(r.t, e['p95'] / DEG, style, label='95th percentile |error|')
        ax.semilogy(r.t, np.where(np.isfinite(e['rms']), sig, np.nan) / DEG, '--' if style == '-' else 's--',
                    label='estimator sigma (RMS over runs)')
        ax.axhline(0.1, color='k', lw=0.8, ls=':', label='0.1 deg')
        ax.set_ylabel('heading error [deg]')
        ax.set_title(f'{r.method}: {r.error.shape[1]} runs, random headings')
        ax.set_ylim(1e-3, 100)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1, 0].set_xlabel('simulation time [s]')
    fig.tight_layout()
    paths.append(out / 'error_vs_time.png')
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4.5))
    for r in results:
        ax.semilogy(r.heading / DEG, np.abs(r.error[-1]) / DEG * 60, '.', ms=3, label=r.method)
    ax.set_xlabel('vehicle heading [deg]')
    ax.set_ylabel(f'|heading error| at {results[0].t[-1]:g} s [arcmin]')
    ax.set_xlim(0, 360)
    ax.axhspan(5, 20, color='grey', alpha=0.15, label="paper's Kalman claim: 5-20 arcmin")
    ax.axhline(6, color='k', lw=0.8, ls=':', label='0.1 deg')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8, loc='lower right')
    ax.set_title('Heading error vs vehicle heading')
    fig.tight_layout()
    paths.append(out / 'error_vs_heading.png')
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def progress_bar(method: str, done: int, total: int) -> None:
    width = 30
    filled = int(width * done / total)
    print(f'\r  {method:20s} [{"#" * filled}{"." * (width - filled)}] {done}/{total}', end='',
          file=sys.stderr, flush=True)
    if done == total:
        print(file=sys.stderr)


def format_summary(summary: dict) -> str:
    lines = []
    for method, s in summary['methods'].items():
        t95 = s['time_to_0.1deg_p95_s']
        first = s['p95_within_0.1deg_from_s']
        lines.append(f"{method}: {s['runs']} runs, {s['wall_s']} s wall; p95 error first within 0.1 deg at "
                     f"{'never' if first is None else f'{first:g} s'}; 95% of runs stay within 0.1 deg to the "
                     f"end from {'never' if not np.isfinite(t95) else f'{t95:g} s'}")
        lo, hi = s['nees_bounds_95']
        for t, a in s['at'].items():
            nees = '-' if a['nees'] is None else f"{a['nees']:.2f} ({'in' if a['nees_inside'] else 'OUT of'} [{lo:.2f}, {hi:.2f}])"
            lines.append(f"  t={t:>4s} s  p50 {a['p50_deg']:.4f}  p95 {a['p95_deg']:.4f}  max {a['max_deg']:.4f}  "
                         f"rms {a['rms_deg']:.4f} deg   NEES {nees}")
    return '\n'.join(lines)


def run(n: int, methods, duration_s: float, seed: int, block: int, every: int, params: dict,
        out: Path | None, plots: bool = True, progress=progress_bar, draw_biases: bool = False) -> dict:
    """The whole study; returns the summary (also written to ``out`` if given)."""
    base = subset(PlatformParams, params)
    ap = subset(AlignmentParams, params)
    runs = scenario(base, n, seed, ap if draw_biases else None)
    by_name = {r.method: r for group in schedule_groups(methods)
               for r in run_methods(group, runs, ap, duration_s, block, every, progress)}
    results = [by_name[m] for m in methods]
    summary = {'runs': n, 'seed': seed, 'duration_s': duration_s, 'biases_drawn_from_priors': draw_biases,
               'methods': {r.method: summarise(r) for r in results}}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / 'summary.json').write_text(json.dumps(summary, indent=2, allow_nan=True))
        write_tables(results, out)
        if plots:
            summary['plots'] = [str(p) for p in plot(results, out)]
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='montecarlo', description=__doc__.splitlines()[0])
    ap.add_argument('-n', '--runs', type=int, default=1000)
    ap.add_argument('--methods', default='double,kalman_two_position,kalman,single',
                    help=f'comma-separated, of {", ".join(METHODS)}')
    ap.add_argument('--duration', type=float, default=900.0, help='sim seconds per run')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--block', type=int, default=500, help='runs stepped at once (memory)')
    ap.add_argument('--every', type=int, default=10, help='record every N steps')
    ap.add_argument('--params-file', help='ROS params YAML (default: the paper case)')
    ap.add_argument('--out', default='out/montecarlo', help='output directory')
    ap.add_argument('--no-plots', action='store_true')
    ap.add_argument('--draw-biases', action='store_true',
                    help="draw each run's systematic drifts and accelerometer bias from the estimators' priors")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(',') if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or args.runs < 1 or args.block < 1 or args.every < 1 or args.duration <= 0:
        print(f'montecarlo: bad arguments ({", ".join(bad) or "runs/block/every/duration"})', file=sys.stderr)
        return 2
    try:
        params = load_yaml(args.params_file) if args.params_file else {}
        summary = run(args.runs, methods, args.duration, args.seed, args.block, args.every, params,
                      Path(args.out), plots=not args.no_plots, draw_biases=args.draw_biases)
    except (OSError, ParameterError) as err:
        print(f'montecarlo: {err}', file=sys.stderr)
        return 2
    print(format_summary(summary))
    print(f'results in {args.out}/ (summary.json, timeseries.csv, runs.csv'
          + (', error_vs_time.png, error_vs_heading.png)' if not args.no_plots else ')'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
