"""The parked vehicle: the gimbal windows' measured noise, and what a vehicle turn does to
the estimators that assume it parked (the two-position filter, double gyrocompassing)."""
import numpy as np
import pytest

from gyrocompass_ros.analysis.montecarlo.runs import scenario
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.estimators.parked import GimbalWindows
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import run_alignment
from gyrocompass_ros.core.units import ARCMIN, DEG


def _window_means(period_s, amplitude_deg, window_s=30.0, h=0.5, duration_s=1800.0, runs=200, seed=1):
    """Feed a swing of random phase per run (and 0.1' of reading noise) to the windows; the
    window means and the noise the windows report for them, per window closed."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, runs)
    win = GimbalWindows(window_s, (0.1 * ARCMIN) ** 2, runs)
    means, noise = [], []
    for k in range(int(duration_s / h) + 1):
        t = k * h
        g = (amplitude_deg * DEG * np.sin(2 * np.pi * t / period_s + phase)
             + 0.1 * ARCMIN * rng.standard_normal(runs))
        w = win.take(t, g, 0.0, turning=False)
        if w is not None:
            means.append(w.mean.copy())
            noise.append(w.noise.copy())
            win.close(w, t, w.due)
    return np.array(means), np.array(noise)


@pytest.mark.parametrize('period_s, amplitude_deg', [(8.0, 1.0), (1.5, 1.0), (100.0, 0.3), (600.0, 0.5)])
def test_the_windows_noise_covers_the_swing_it_is_not_told(period_s, amplitude_deg):
    """Over swings fast and slow beside the 30-s window, the noise a window reports (its 95 %
    upper bound, from the scatter of the windows before it about their line) covers the
    scatter of the window means about the line of the whole record: z^2 averages at most
    ~1 over the second half of 30 min, and a fast swing is averaged out, not taken as noise."""
    means, noise = _window_means(period_s, amplitude_deg)
    k = np.arange(len(means))
    slope, offset = np.polyfit(k, means, 1)                     # per run (columns)
    line = offset + slope * k[:, None]
    later = slice(len(means) // 2, None)
    z2 = np.mean((means - line)[later] ** 2 / noise[later])
    assert z2 <= 1.2, z2
    # the measured noise, not the within-window spread: a fast swing is averaged out
    if period_s <= 8.0:
        assert np.sqrt(np.median(noise[later])) < 0.05 * amplitude_deg * DEG


def _misleading(tr) -> int:
    ok = np.isfinite(tr.sigma) & (tr.sigma < 1.0)
    return int(((np.abs(tr.error) > 4 * tr.sigma) & ok).sum())


@pytest.mark.parametrize('method', ['kalman_two_position', 'double'])
@pytest.mark.parametrize('change_deg, at_s', [(0.5, 300.0), (5.0, 300.0), (-2.0, 700.0)])
def test_a_vehicle_turn_restarts_and_misleads_no_one(method, change_deg, at_s):
    """A vehicle that turns during the alignment (1 deg/s): the estimator restarts (double:
    the position is invalid), and no published heading is beyond 4 sigma."""
    runs = scenario(PlatformParams(heading_change_deg=change_deg, heading_change_time_s=at_s,
                                   heading_change_rate_deg_s=1.0), 20, 4)
    est = make_estimator(AlignmentParams(), 20, method)
    tr, _ = run_alignment(PlatformModel(runs), est, 900.0)
    assert est.restarts >= 1 and any('vehicle' in e for e in est.events), est.events
    assert _misleading(tr) == 0


def test_a_parked_vehicle_restarts_nothing():
    runs = scenario(PlatformParams(), 40, 5)
    for method in ('kalman_two_position', 'double'):
        est = make_estimator(AlignmentParams(), 40, method)
        tr, _ = run_alignment(PlatformModel(runs), est, 900.0)
        assert est.restarts == 0 and np.all(tr.sigma[-1] < 0.1 * DEG), (method, est.events)
