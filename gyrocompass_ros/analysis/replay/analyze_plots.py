"""PNG plots of ``analyze``, in the spirit of the paper's figs. 4-7 (matplotlib, Agg).

* ``heading_error.png`` -- per method, the heading error against the truth with its
  +-sigma and +-3 sigma bands and the +-0.1 deg goal, on a symmetric-log axis (the
  errors run from tens of degrees down to hundredths); the estimate itself when the bag
  has no truth;
* ``platform.png`` -- the readings the estimators work from: accelerometer angles,
  integrator outputs and the gimbal angle (figs. 4-5);
* ``drift.png`` -- the horizontal drift estimates with +-sigma against the truth, over
  the prior's range and zoomed to the truth (fig. 7).

Every plot shades the recorded turn.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import NullLocator  # noqa: E402

from ...core.params import AlignmentParams  # noqa: E402
from ...core.units import ARCMIN, DEG_PER_H  # noqa: E402
from .bag_replay import BagStreams, turns  # noqa: E402

BOUND_DEG = 0.1
COLORS = {'double': 'tab:blue', 'kalman_two_position': 'tab:green',
          'kalman_consistent': 'tab:orange', 'kalman_paper': 'tab:brown', 'single': 'tab:purple',
          'alignment_node': 'black'}
TURN_COLOR = '0.85'
DPI = 110
HEADING_LINTHRESH_DEG = 0.01   # the heading error axis is linear within +-0.01 deg
TILT_LINTHRESH_ARCMIN = 0.1    # the tilt axis is linear within +-0.1 arcmin
SOLVE_POINTS = 3               # a trace with this few estimates is drawn as points
DRIFT_ZOOM_DEG_H = 0.1         # half-height of the zoomed drift panels around the truth
TIME_LABEL = 'time since the first sample [s]'


def color(label: str) -> str:
    return COLORS.get(label, 'tab:gray')


def _shade_turns(ax, streams: BagStreams, p: AlignmentParams) -> None:
    """Shade each recorded turn, from the last sample at rest to the end of the motion."""
    e = streams.elapsed
    for a, b in turns(streams, p):
        ax.axvspan(e[max(a - 1, 0)], e[b - 1], color=TURN_COLOR, zorder=0)


def _symlog(ax, linthresh: float, top: float) -> None:
    """Symmetric-log y axis within +-``top`` with decade ticks written as plain numbers."""
    ax.set_yscale('symlog', linthresh=linthresh, linscale=0.5)
    ax.set_ylim(-top, top)
    decades = [linthresh * 10 ** k for k in range(8) if linthresh * 10 ** k <= top]
    ticks = [-d for d in reversed(decades)] + [0.0] + decades
    ax.set_yticks(ticks, [f'{v:g}' for v in ticks])
    ax.yaxis.set_minor_locator(NullLocator())


def _top(*arrays, floor: float, cap: float) -> float:
    """1.5 x the largest finite magnitude in ``arrays``, at least ``floor``, at most ``cap``."""
    values = np.abs(np.concatenate([np.ravel(a) for a in arrays]))
    values = values[np.isfinite(values)]
    return min(max(float(values.max()) if values.size else floor, floor) * 1.5, cap)


def _final_summary(r) -> str:
    f = r.final()
    if math.isfinite(f['error_deg']):
        return f'final error {f["error_deg"]:+.3f}°, σ {f["sigma_deg"]:.3f}° at {f["time_s"]:.0f} s'
    if math.isfinite(f['heading_deg']):
        return f'final {f["heading_deg"]:.3f}°, σ {f["sigma_deg"]:.3f}° at {f["time_s"]:.0f} s'
    return 'no estimate' + (f' ({r.schedule.problem})' if r.schedule.problem else '')


def plot_heading_error(path: Path, streams: BagStreams, results, p: AlignmentParams) -> Path:
    """Heading error (or estimate, without truth) with +-sigma and +-3 sigma, per method."""
    rows = max(len(results), 1)
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.3 * rows + 1.0), sharex=True, squeeze=False)
    truth = streams.truth_heading is not None
    for ax, r in zip(axes[:, 0], results):
        _shade_turns(ax, streams, p)
        ax.set_title(f'{r.label}: {_final_summary(r)}', fontsize=10, loc='left')
        ax.grid(True, which='major', alpha=0.3)
        ax.set_ylabel('error [deg]' if truth else 'heading [deg]')
        if r.trace is None:
            continue
        tr = r.trace
        estimated = np.isfinite(tr.heading[:, 0])
        sigma = np.where(estimated, np.degrees(tr.sigma[:, 0]), np.nan)
        center = np.degrees(tr.error[:, 0]) if truth else np.degrees(tr.heading[:, 0]) % 360.0
        ref = np.zeros_like(center) if truth else center
        c = color(r.label)
        if estimated.sum() <= SOLVE_POINTS:
            k = np.flatnonzero(estimated)
            ax.errorbar(tr.t[k], center[k], yerr=3 * sigma[k], fmt='none', ecolor=c, alpha=0.35,
                        capsize=4)
            ax.errorbar(tr.t[k], center[k], yerr=sigma[k], fmt='o', color=c, capsize=3)
        else:
            ax.fill_between(tr.t, ref - 3 * sigma, ref + 3 * sigma, color=c, alpha=0.12, lw=0)
            ax.fill_between(tr.t, ref - sigma, ref + sigma, color=c, alpha=0.3, lw=0)
            ax.plot(tr.t, center, color=c, lw=1.1)
        if truth:
            for bound in (BOUND_DEG, -BOUND_DEG):
                ax.axhline(bound, color='k', ls='--', lw=0.8)
            _symlog(ax, HEADING_LINTHRESH_DEG, _top(center, 3 * sigma, floor=2 * BOUND_DEG, cap=180.0))
    axes[-1, 0].set_xlabel(TIME_LABEL)
    what = 'Heading error vs truth' if truth else 'Heading estimate'
    fig.suptitle(f'{what} with ±σ and ±3σ (symmetric log scale) — {streams.path.name}')
    handles = [Line2D([], [], color='0.3', lw=1.1, label='error' if truth else 'estimate'),
               Patch(color='0.3', alpha=0.45, label='±σ'), Patch(color='0.3', alpha=0.15, label='±3σ'),
               Patch(color=TURN_COLOR, label='180° turn')]
    if truth:
        handles.append(Line2D([], [], color='k', ls='--', lw=0.8, label=f'±{BOUND_DEG:g}°'))
    fig.legend(handles=handles, loc='upper center', ncol=len(handles), fontsize=8,
               bbox_to_anchor=(0.5, 1.0 - 0.45 / fig.get_figheight()))
    fig.tight_layout(rect=(0, 0, 1, 1.0 - 0.55 / fig.get_figheight()))
    return _save(fig, path)


def plot_platform(path: Path, streams: BagStreams, p: AlignmentParams) -> Path:
    """Accelerometer angles, integrator outputs and the gimbal angle vs time."""
    e = streams.elapsed
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    tilt = streams.tilt / ARCMIN
    for i, axis in enumerate('xy'):
        a1.plot(e, tilt[:, i], lw=1.0, label=f'α{axis}')
        a2.plot(e, streams.velocity[:, i], lw=1.0, label=f'V{axis}')
    _symlog(a1, TILT_LINTHRESH_ARCMIN, _top(tilt, floor=1.0, cap=1e4))
    a1.set_ylabel('angle [arcmin]')
    a1.set_title('Levelling: accelerometer angles α (symmetric log scale)', fontsize=10, loc='left')
    a2.set_ylabel('integrator output [m/s]')
    a2.set_title('Integrator outputs V (at rest they carry the Earth rate: R(u_η − ε_y), '
                 'R(ε_x − u_ξ))', fontsize=10, loc='left')
    a3.plot(e, np.degrees(streams.gimbal_angle), lw=1.0, color='tab:red', label='azimuth joint')
    a3.set_ylabel('gimbal angle [deg]')
    a3.set_title('Angle sensor: platform vs vehicle (the vehicle swing and the turn)',
                 fontsize=10, loc='left')
    a3.set_xlabel(TIME_LABEL)
    for ax in (a1, a2, a3):
        _shade_turns(ax, streams, p)
        ax.grid(True, alpha=0.3)
        ax.legend(handles=ax.get_legend_handles_labels()[0] + [Patch(color=TURN_COLOR, label='180° turn')],
                  loc='upper right', fontsize=8)
    fig.suptitle(f'Platform readings — {streams.path.name}')
    fig.tight_layout()
    return _save(fig, path)


def plot_drift(path: Path, streams: BagStreams, results, p: AlignmentParams) -> Path:
    """Drift estimates x/y with +-sigma per method against the truth; full and zoomed."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.5), sharex=True)
    e = streams.elapsed
    has_truth = streams.truth_drift is not None
    for i, axis in enumerate('xy'):
        truth = streams.truth_drift[:, i] / DEG_PER_H if has_truth else None
        for zoomed, ax in enumerate(axes[i]):
            _shade_turns(ax, streams, p)
            if truth is not None:
                ax.plot(e, truth, color='k', lw=1.0, ls='--', label='truth')
            for r in results:
                _drift_estimate(ax, r, i)
            ax.grid(True, alpha=0.3)
            if truth is not None:
                center = float(np.nanmean(truth))
                half = DRIFT_ZOOM_DEG_H if zoomed else p.drift_prior_deg_h + 0.5
                ax.set_ylim(center - half, center + half)
            ax.set_ylabel(f'drift {axis} [deg/h]')
    handles, _ = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles=handles + [Patch(color=TURN_COLOR, label='180° turn')], loc='upper center',
               ncol=len(handles) + 1, fontsize=8, bbox_to_anchor=(0.5, 0.95))
    axes[0, 0].set_title(f'estimates ±σ over the prior (± {p.drift_prior_deg_h:g} deg/h)',
                         fontsize=10, loc='left')
    axes[0, 1].set_title(f'zoom: truth ± {DRIFT_ZOOM_DEG_H:g} deg/h' if has_truth else 'estimates ±σ',
                         fontsize=10, loc='left')
    for ax in axes[-1]:
        ax.set_xlabel(TIME_LABEL)
    fig.suptitle('Horizontal gyro drifts in platform axes (truth: systematic + random part) '
                 f'— {streams.path.name}')
    fig.tight_layout(rect=(0, 0, 1, 0.91))
    return _save(fig, path)


def _drift_estimate(ax, r, i: int) -> None:
    """One method's drift estimate on axis ``i`` with its +-sigma band (points if few)."""
    tr = r.trace
    if tr is None or not np.isfinite(tr.drift[:, 0, i]).any():
        return
    d = tr.drift[:, 0, i] / DEG_PER_H
    s = tr.drift_sigma[:, 0, i] / DEG_PER_H
    finite = np.isfinite(d)
    c = color(r.label)
    if finite.sum() <= SOLVE_POINTS:
        ax.errorbar(tr.t[finite], d[finite], yerr=s[finite], fmt='o', color=c, capsize=3,
                    label=r.label)
    else:
        ax.plot(tr.t, d, color=c, lw=1.1, label=r.label)
        ax.fill_between(tr.t, d - s, d + s, color=c, alpha=0.2, lw=0)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_all(out: Path, streams: BagStreams, results, p: AlignmentParams) -> list[Path]:
    """Write the three plots into ``out`` (created if needed); return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    return [plot_heading_error(out / 'heading_error.png', streams, results, p),
            plot_platform(out / 'platform.png', streams, p),
            plot_drift(out / 'drift.png', streams, results, p)]
