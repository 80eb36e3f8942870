"""Plots of a Monte Carlo study: error vs time and heading (one point), curves vs swept parameters."""
from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_study(out: Path, names, rows, series, runs, spec, has_limit: bool) -> list[Path]:
    if not names:
        return [plot_error_vs_time(out, series, spec), plot_error_vs_heading(out, runs, spec)]
    paths = []
    for name in names:
        paths.append(plot_vs_parameter(out, names, name, rows, spec, has_limit))
        paths.append(plot_time_to_aligned(out, names, name, rows, spec))
    return paths


def plot_error_vs_time(out: Path, series, spec) -> Path:
    plt = _plt()
    methods = list(spec.methods)
    fig, axes = plt.subplots(len(methods), 1, figsize=(9, 3.2 * len(methods)), sharex=True, squeeze=False)
    for ax, m in zip(axes[:, 0], methods):
        r = np.array([row[1:] for row in series if row[0] == m], float)
        t, p95, rms, sig = r[:, 0], r[:, 2], r[:, 4], r[:, 5]
        style = 'o-' if np.isfinite(rms).sum() < 5 else '-'      # double: one answer at the end
        ax.semilogy(t, np.where(np.isfinite(rms), rms, np.nan), style, label='Monte Carlo RMS error')
        ax.semilogy(t, np.where(np.isfinite(p95), p95, np.nan), style, label='95th percentile |error|')
        ax.semilogy(t, sig, '--' if style == '-' else 's--', label='estimator sigma (RMS over runs)')
        ax.axhline(spec.bound_deg, color='k', lw=0.8, ls=':', label=f'{spec.bound_deg:g} deg')
        ax.set_ylabel('heading error [deg]')
        ax.set_title(f'{m}: {spec.runs} runs, random headings and swing phases')
        ax.set_ylim(1e-3, 100)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1, 0].set_xlabel('simulation time [s]')
    fig.tight_layout()
    path = out / 'error_vs_time.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_error_vs_heading(out: Path, runs, spec, max_runs: int = 20000) -> Path:
    """Final |error| against heading per run; ``runs(max_runs)`` yields the per-run rows."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    rows = [(row[0], row[2], row[4]) for row in runs(max_runs) if row[1] < max_runs]
    for m in spec.methods:
        r = [(h, e) for mm, h, e in rows if mm == m]
        h, e = np.array(r).T
        ax.semilogy(h, np.abs(e) * 60, '.', ms=3, label=m)
    ax.set_xlabel('vehicle heading [deg]')
    ax.set_ylabel(f'|heading error| at {spec.duration_s:g} s [arcmin]')
    ax.set_xlim(0, 360)
    ax.axhspan(5, 20, color='grey', alpha=0.15, label="paper's Kalman claim: 5-20 arcmin")
    ax.axhline(spec.bound_deg * 60, color='k', lw=0.8, ls=':', label=f'{spec.bound_deg:g} deg')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8, loc='lower right')
    ax.set_title('Heading error vs vehicle heading'
                 + (f' (first {max_runs} runs)' if spec.runs > max_runs else ''))
    fig.tight_layout()
    path = out / 'error_vs_heading.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _x(values):
    """Swept values as x positions (numbers as they are, strings as categories)."""
    if all(isinstance(v, (int, float)) for v in values):
        return np.asarray(values, float), None
    cats = list(dict.fromkeys(values))
    return np.array([cats.index(v) for v in values], float), cats


def _curves(names, name, rows, method, key, t=None):
    """(label suffix, xs, ys) per combination of the other swept parameters."""
    others = [n for n in names if n != name]
    sel = [r for r in rows if r['method'] == method and (t is None or r['t_s'] == t)]
    combos = list(dict.fromkeys(tuple(r[n] for n in others) for r in sel))
    for combo in combos:
        rs = [r for r in sel if tuple(r[n] for n in others) == combo]
        if t is None:                      # one value per point: take the first report time's row
            seen, uniq = set(), []
            for r in rs:
                if r[name] not in seen:
                    seen.add(r[name])
                    uniq.append(r)
            rs = uniq
        label = ', '.join(f'{n}={v}' for n, v in zip(others, combo))
        yield label, [r[name] for r in rs], [r[key] for r in rs]


def plot_vs_parameter(out: Path, names, name, rows, spec, has_limit: bool) -> Path:
    """p95 |error| at each report time against ``name``, one line per method (and limit)."""
    plt = _plt()
    times = sorted({r['t_s'] for r in rows})
    fig, axes = plt.subplots(1, len(times), figsize=(4.2 * len(times), 4.2), sharey=True, squeeze=False)
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    styles = ['-', '--', '-.', ':']
    for ax, t in zip(axes[0], times):
        for mi, m in enumerate(spec.methods):
            c = colors[mi % len(colors)]
            for ci, (label, xs, ys) in enumerate(_curves(names, name, rows, m, 'p95_deg', t)):
                x, cats = _x(xs)
                y = np.array([np.nan if v is None else v for v in ys], float)
                ax.semilogy(x, y, 'o' + styles[ci % 4], color=c, ms=3,
                            label=m + (f' ({label})' if label else ''))
                if cats:
                    ax.set_xticks(range(len(cats)), cats)
            if has_limit:
                for label, xs, ys in _curves(names, name, rows, m, 'limit_sigma_deg', t):
                    if any(v is not None for v in ys):
                        x, _ = _x(xs)
                        y = np.array([np.nan if v is None else 1.96 * v for v in ys], float)
                        ax.semilogy(x, y, lw=2.5, alpha=0.35, color=c,
                                    label=f'{m}: 1.96 x covariance limit' + (f' ({label})' if label else ''))
        ax.axhline(spec.bound_deg, color='k', lw=0.8, ls=':')
        ax.set_title(f'p95 |heading error| at {t:g} s')
        ax.set_xlabel(name)
        ax.grid(True, which='both', alpha=0.3)
    axes[0, 0].set_ylabel('p95 |heading error| [deg]')
    axes[0, -1].legend(fontsize=7, loc='best')
    fig.suptitle(f'{spec.runs} runs per point and method')
    fig.tight_layout()
    path = out / f'p95_vs_{name}.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_time_to_aligned(out: Path, names, name, rows, spec) -> Path:
    """95th-percentile time to stay within the bound against ``name``, per method."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for m, marker in zip(spec.methods, itertools.cycle('os^vD')):
        for label, xs, ys in _curves(names, name, rows, m, 'time_to_0.1deg_p95_s'):
            x, cats = _x(xs)
            y = np.array([np.nan if v is None else v for v in ys], float)
            line, = ax.plot(x, y, marker + '-', ms=4, label=m + (f' ({label})' if label else ''))
            never = np.isnan(y)
            if never.any():
                ax.plot(x[never], np.full(never.sum(), spec.duration_s), 'x', color=line.get_color(), ms=7)
            if cats:
                ax.set_xticks(range(len(cats)), cats)
    ax.axhline(spec.duration_s, color='k', lw=0.8, ls=':', label=f'x: never within {spec.bound_deg:g} deg')
    ax.set_xlabel(name)
    ax.set_ylabel(f'95% of runs stay within {spec.bound_deg:g} deg from [s]')
    ax.set_title(f'time to aligned ({spec.bound_deg:g} deg), {spec.runs} runs per point')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / f'time_to_aligned_vs_{name}.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
