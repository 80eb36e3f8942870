"""Regenerate the paper's figures 4-7 and the figures quoted in RESULTS.md.

    python -m gyrocompass_ros.analysis.cli.results [--out docs/figures]

Runs the paper case (config/paper.yaml = the schema defaults) through the core model
and estimators and prints each number RESULTS.md quotes, with the theoretical limits.
The Monte Carlo figures come from the ``montecarlo`` command.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ...core.angles import wrap_pi
from ...core.estimators import KalmanEstimator, PaperModel, make_estimator
from ...core.kalman_model import LinearWorld
from ...core.params import AlignmentParams, PlatformParams
from ...core.platform import PlatformModel, correction_rate
from ...core.procedure import run_alignment
from ...core.units import ARCMIN, DEG, DEG_PER_H, EARTH_RADIUS, EARTH_RATE


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def limits(p: PlatformParams, ap: AlignmentParams) -> dict:
    """Closed-form limits of the paper case [deg]."""
    u_n = EARTH_RATE * np.cos(p.latitude_rad)
    ex, ey, _ = p.drift_rad_s
    chi = p.vehicle_heading_deg * DEG
    single = wrap_pi(np.arctan2(u_n * np.sin(chi) + ex, u_n * np.cos(chi) - ey) - chi)
    return {
        'single_gc_closed_form_error_deg': single / DEG,
        'indexing_half_error_deg': p.indexing_error_arcmin * ARCMIN / 2 / DEG,
        'drift_change_floor_deg': (p.random_drift_sigma_deg_h * DEG_PER_H) / (2 * u_n) / DEG,
        'platform_swing_closed_form_deg': p.swing_amplitude_deg / np.sqrt(
            1 + (2 * np.pi * p.azimuth_stabilisation_tau_s / p.swing_period_s) ** 2),
        'levelling_decay_per_s': p.k_n_m_s / EARTH_RADIUS / 2,
    }


def figure4_single(p: PlatformParams, ap: AlignmentParams, out: Path) -> dict:
    """Paper fig. 4: levelling transient and single gyrocompassing with 3 deg/h drifts, 400 s."""
    est = make_estimator(ap.replace(position1_time_s=30.0, window_s=30.0), 1, 'single')
    tr, truth = run_alignment(PlatformModel(p), est, 400.0)
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(truth.t, truth.alpha[:, 0, 0] / ARCMIN, label='alpha_x')
    ax[0].plot(truth.t, truth.alpha[:, 0, 1] / ARCMIN, label='alpha_y')
    ax[0].set_ylabel('tilt [arcmin]')
    ax[1].plot(truth.t, truth.velocity[:, 0, 0], label='V_x')
    ax[1].plot(truth.t, truth.velocity[:, 0, 1], label='V_y')
    ax[1].set_ylabel('integrator output [m/s]')
    ax[2].plot(tr.t, tr.error[:, 0] / DEG, color='C3')
    ax[2].set_ylabel('single-GC heading error [deg]')
    ax[2].set_xlabel('time [s]')
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc='upper right') if a.get_legend_handles_labels()[0] else None
    fig.suptitle('Fig. 4: single gyrocompassing, drifts 3 deg/h (paper: ~35 deg error)')
    fig.tight_layout()
    fig.savefig(out / 'fig4_single.png', dpi=110)
    plt.close(fig)
    return {'single_gc_error_at_400s_deg': float(tr.error[-1, 0] / DEG)}


def figure5_double(p: PlatformParams, ap: AlignmentParams, out: Path) -> dict:
    """Paper figs. 5-6: double gyrocompassing with the swing, V averaged over the last 30 s."""
    est = make_estimator(ap, 1, 'double')
    tr, truth = run_alignment(PlatformModel(p), est, ap.duration_s)
    m = PlatformModel(p)
    vss = m.steady_velocity()
    rates = []
    for _ in range(int(ap.duration_s / p.step_s)):
        rates.append(np.abs(correction_rate(m.sample().true_velocity - vss)).max())
        m.step()
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(truth.t, truth.velocity[:, 0, 0], label='V_x')
    ax[0].plot(truth.t, truth.velocity[:, 0, 1], label='V_y')
    P1, P2, W = ap.position1_time_s, ap.position2_time_s, ap.window_s
    t_turn_end = P1 + 180.0 / p.slew_rate_deg_s
    for a0, a1 in ((P1 - W, P1), (t_turn_end + P2 - W, t_turn_end + P2)):
        ax[0].axvspan(a0, a1, color='grey', alpha=0.3)
    ax[0].set_ylabel('V [m/s]  (grey: windows)')
    ax[1].plot(truth.t, np.unwrap(truth.gimbal_angle[:, 0]) / DEG, label='gimbal reading')
    ax[1].set_ylabel('gimbal [deg]')
    ax[2].plot(tr.t, tr.error[:, 0] / DEG, '.-', color='C3', ms=3)
    ax[2].set_xlim(ax[0].get_xlim())
    ax[2].set_ylabel('double-GC heading error [deg]')
    ax[2].set_xlabel('time [s]')
    for a in ax:
        a.grid(alpha=0.3)
    ax[0].legend(loc='upper right')
    final = float(tr.error[-1, 0] / DEG)
    fig.suptitle(f'Figs. 5-6: double gyrocompassing, final error {final:.3f} deg (paper: <= 0.1 deg)')
    fig.tight_layout()
    fig.savefig(out / 'fig5_double.png', dpi=110)
    plt.close(fig)
    return {'double_error_deg': final, 'double_sigma_deg': float(tr.sigma[-1, 0] / DEG),
            'double_drift_error_deg_h': ((tr.drift[-1, 0] - truth.drift[-1, 0, :2]) / DEG_PER_H).tolist(),
            'peak_levelling_rate_per_s': float(max(rates))}


def figure6_swing(p: PlatformParams, out: Path) -> dict:
    """The vehicle swing and what the azimuth-stabilised platform keeps of it."""
    m = PlatformModel(p.replace(gimbal_noise_arcmin=0.0))
    t, veh, plat = [], [], []
    for _ in range(int(60 / p.step_s)):
        s = m.sample()
        t.append(s.t)
        veh.append(s.vehicle_heading[0])
        plat.append(s.platform_azimuth[0])
        m.step()
    veh, plat = np.array(veh) / DEG, np.array(plat) / DEG
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(t, veh - veh.mean(), label='vehicle heading - mean')
    ax.plot(t, (plat - plat.mean()) * 10, label='platform azimuth - mean, x10')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('[deg]')
    ax.grid(alpha=0.3)
    ax.legend()
    ratio = np.ptp(veh) / np.ptp(plat)
    ax.set_title(f'Azimuth swing 1 deg / 8 s smoothed {ratio:.0f}x by the platform (paper: ~20x)')
    fig.tight_layout()
    fig.savefig(out / 'fig6_swing.png', dpi=110)
    plt.close(fig)
    return {'platform_swing_deg': float(np.ptp(plat) / 2), 'swing_smoothing': float(ratio)}


def figure7_kalman(p: PlatformParams, ap: AlignmentParams, out: Path) -> dict:
    """Paper fig. 7: Kalman estimators - two-position, consistent one-position, paper variant."""
    tr2, _ = run_alignment(PlatformModel(p), make_estimator(ap, 1, 'kalman_two_position'), 300.0)
    tr1, _ = run_alignment(PlatformModel(p), make_estimator(ap, 1, 'kalman'), 300.0)
    # the paper variant in the world of its own A (Kalman case: ebar_y = -ebar_x, h = 1 s)
    pp = ap.replace(kalman_variant='paper', step_s=1.0)
    world = LinearWorld(pp, 'paper', p.vehicle_heading_deg * DEG,
                        np.array([p.drift_x_deg_h, -p.drift_x_deg_h]) * DEG_PER_H,
                        tilt_rad=(p.initial_tilt_x_deg * DEG, p.initial_tilt_y_deg * DEG))
    est = KalmanEstimator(pp, 1, PaperModel)
    u, tp = [], []
    for _ in range(901):
        tilt, vel = world.reading()
        est.update(world.t, tilt, vel, np.zeros(1), np.zeros(1))
        u.append(est.x[0, 4:6].copy())
        tp.append(world.t)
        world.step()
    u = np.array(u)
    avg = np.array([u[max(0, k - 300):k + 1].mean(axis=0) for k in range(len(u))])
    err_paper = wrap_pi(np.arctan2(-avg[:, 0], avg[:, 1]) - world.heading()[0]) / DEG
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(8, 9))
    for a, tr, title in ((ax[0], tr2, 'two-position Kalman (turn at 40 s)'),
                         (ax[1], tr1, 'consistent one-position Kalman: honest, not aligned')):
        a.plot(tr.t, tr.error[:, 0] / DEG, label='error')
        a.fill_between(tr.t, -3 * tr.sigma[:, 0] / DEG, 3 * tr.sigma[:, 0] / DEG, alpha=0.2,
                       label='+-3 sigma')
        a.set_title(title)
        a.set_ylabel('heading error [deg]')
        a.grid(alpha=0.3)
        a.legend(loc='upper right')
    ax[0].set_ylim(-0.5, 0.5)
    ax[1].set_ylim(-120, 120)
    ax[2].plot(tp, err_paper)
    ax[2].set_ylim(-2, 2)
    ax[2].axhspan(-0.3, 0.3, color='grey', alpha=0.2, label="paper's <= 0.3 deg")
    ax[2].set_title('paper variant (A as printed, F = I + A h, Q = I) in a world obeying that A, '
                    'u averaged over 5 min', fontsize=9)
    ax[2].set_ylabel('heading error [deg]')
    ax[2].set_xlabel('time [s]')
    ax[2].grid(alpha=0.3)
    ax[2].legend(loc='upper right')
    fig.tight_layout()
    fig.savefig(out / 'fig7_kalman.png', dpi=110)
    plt.close(fig)
    k120 = int(np.searchsorted(tr2.t, 120.0))
    return {'two_position_error_120s_deg': float(tr2.error[k120, 0] / DEG),
            'two_position_sigma_120s_deg': float(tr2.sigma[k120, 0] / DEG),
            'consistent_single_error_deg': float(tr1.error[-1, 0] / DEG),
            'consistent_single_sigma_deg': float(tr1.sigma[-1, 0] / DEG),
            'paper_variant_paper_world_error_600s_deg': float(err_paper[600])}


def main(argv=None) -> int:
    ap_ = argparse.ArgumentParser(prog='results', description=__doc__.splitlines()[0])
    ap_.add_argument('--out', default='docs/figures')
    args = ap_.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    p, ap = PlatformParams(), AlignmentParams()
    figures = {}
    figures.update(figure4_single(p, ap, out))
    figures.update(figure5_double(p, ap, out))
    figures.update(figure6_swing(p, out))
    figures.update(figure7_kalman(p, ap, out))
    for k, v in {**limits(p, ap), **figures}.items():
        print(f'{k:45s} {np.round(v, 4).tolist() if isinstance(v, list) else f"{v:.4g}"}')
    print(f'figures in {out}/')
    return 0


if __name__ == '__main__':
    sys.exit(main())
