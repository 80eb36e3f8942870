"""Strapdown coarse and fine alignment: exact without errors (sway, mounting and rotation
included), the coarse sigma's closed form, honest sigma across the three grades (NEES inside
its chi-square bounds with fixed seeds; tactical degrees; MEMS not aligned), restarts on gaps,
and a run the same in any batch."""
import numpy as np
import pytest
from scipy.stats import chi2

from gyrocompass_ros.core.schema import load_yaml
from gyrocompass_ros.core.strapdown.estimators import UNALIGNED_SIGMA, make_strapdown
from gyrocompass_ros.core.strapdown.imu import ImuBlock
from gyrocompass_ros.core.strapdown.model import StrapdownModel
from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from gyrocompass_ros.core.strapdown.procedure import run_strapdown
from gyrocompass_ros.core.units import DEG, DEG_PER_H, EARTH_RATE

CONFIG = __import__('pathlib').Path(__file__).resolve().parents[2] / 'config'
METHODS = ('strapdown_coarse', 'strapdown_kalman')


def grade(name, **over):
    vals = dict(load_yaml(CONFIG / f'strapdown_{name}.yaml'), **over)
    return (StrapdownParams.from_mapping(vals, unknown='ignore'),
            StrapdownAlignmentParams.from_mapping(vals, unknown='ignore'))


def population(base, n, seed=0):
    rng = np.random.default_rng(seed)
    return [base.replace(vehicle_heading_deg=float(h), seed=seed * 100000 + i)
            for i, h in enumerate(rng.uniform(0.0, 360.0, n))]


def at(trace, t_s):
    k = int(np.searchsorted(trace.t, t_s - 1e-6))
    return trace.error[k], trace.sigma[k]


def nees_bounds(n, dof=1):
    return chi2.ppf(0.005, n * dof) / n, chi2.ppf(0.995, n * dof) / n


@pytest.mark.parametrize('output,share', [('increment', 0.01), ('rate', 0.25)])
def test_without_errors_both_methods_find_the_heading_through_sway_mounting_and_a_rotation(output, share):
    """Sway of 2 deg in roll (hundreds of deg/h on the gyros), gusts, a mounting rotation and a
    half turn: the error is a small share of sigma -- with increments what is left of the fit, with
    rates also the trapezoid's error on rate samples in 2-Hz gusts."""
    p, ap = grade('navigation', sway_roll_deg=2.0, sway_pitch_deg=1.5, sway_yaw_deg=1.0, gust_sigma_deg=0.3,
                  mount_roll_deg=3.0, mount_pitch_deg=-2.0, mount_yaw_deg=90.0, imu_output=output)
    runs = [p.replace(vehicle_heading_deg=h) for h in (0.0, 97.0, 200.0, 301.0)]
    traces, _ = run_strapdown(runs, ap, METHODS, 150.0, model=StrapdownModel(runs, errors=False))
    for tr in traces:
        later = tr.t >= 15.0
        assert np.max(np.abs(tr.error[later]) / tr.sigma[later]) < share, tr.name
    quiet, qap = grade('navigation', sway_roll_deg=0.0, sway_pitch_deg=0.0, sway_yaw_deg=0.0,
                       gust_sigma_deg=0.0)
    traces, _ = run_strapdown([quiet], qap, METHODS, 100.0, model=StrapdownModel([quiet], errors=False))
    assert all(np.max(np.abs(tr.error[tr.t >= 15.0])) < 1e-3 * DEG for tr in traces), \
        [np.max(np.abs(tr.error[tr.t >= 15.0])) / DEG for tr in traces]


def test_coarse_sigma_is_its_closed_form():
    """Level, no bias instability: sigma^2 = (sigma_b / (Omega cos lat))^2 + 6 N^2 / (5 T (Omega cos lat)^2)
    + 12 VRW^2 / (T^3 (g Omega cos lat)^2) + N^2 T / 2 at the end of the window."""
    p, ap = grade('tactical', vehicle_roll_deg=0.0, vehicle_pitch_deg=0.0, gyro_bias_instability_deg_h=0.0,
                  rotation_count=0)
    traces, _ = run_strapdown([p], ap, ('strapdown_coarse',), 61.0, model=StrapdownModel([p], errors=False))
    un = EARTH_RATE * np.cos(ap.latitude_deg * DEG)
    N, vrw, T = ap.gyro_arw_deg_rt_h * DEG / 60, ap.accel_vrw_m_s_rt_h / 60, 59.0
    g = 9.80619920
    want = np.sqrt((ap.gyro_bias_deg_h * DEG_PER_H / un) ** 2 + 6 * N ** 2 / (5 * T * un ** 2)
                   + 12 * vrw ** 2 / (T ** 3 * (g * un) ** 2) + N ** 2 * T / 2)
    assert at(traces[0], 60.0)[1][0] == pytest.approx(want, rel=0.02)


@pytest.mark.parametrize('name', ['navigation', 'tactical'])
def test_sigma_is_honest(name):
    """NEES of 120 runs inside the 99% chi-square bounds before and after the rotation, every
    error within 4 sigma; the tactical grade says degrees."""
    p, ap = grade(name)
    traces, _ = run_strapdown(population(p, 120, seed=3), ap, METHODS, 300.0)
    lo, hi = nees_bounds(120)
    for tr in traces:
        for t_s in (50.0, 120.0, 300.0):
            e, s = at(tr, t_s)
            z2 = (e / s) ** 2
            assert lo <= np.mean(z2) <= hi, (tr.name, t_s, np.mean(z2))
        finite = np.isfinite(tr.sigma) & (tr.t[:, None] >= 10.0)
        assert np.all(np.abs(tr.error[finite]) <= 4 * tr.sigma[finite]), tr.name
    kal = traces[1]
    if name == 'navigation':
        assert kal.time_aligned is not None and np.sqrt(np.mean(at(kal, 300.0)[0] ** 2)) < 0.06 * DEG
    else:
        assert kal.time_aligned is None and 1.0 * DEG < np.sqrt(np.mean(at(kal, 300.0)[1] ** 2)) < 5.0 * DEG


def test_mems_is_honestly_not_aligned():
    p, ap = grade('mems')
    traces, _ = run_strapdown(population(p, 40, seed=5), ap, METHODS, 200.0)
    for tr in traces:
        assert tr.time_aligned is None
        assert np.all(tr.sigma[tr.t >= 10.0] == UNALIGNED_SIGMA)


def test_a_gap_restarts_the_alignment_from_the_next_sample():
    p, ap = grade('navigation')
    m = StrapdownModel([p])
    est = make_strapdown(ap, 1)
    for _ in range(20):
        est.update_sample(m.block(100))
    blk = m.block(100)
    m.block(200)                                   # 2 s lost
    nxt = m.block(100)
    cut = ImuBlock(np.concatenate([blk.t, nxt.t]), np.concatenate([blk.gyro, nxt.gyro], 1),
                   np.concatenate([blk.accel, nxt.accel], 1))
    est.update_sample(cut)
    assert est.restarts == 1 and 'gap of 2.010 s' in est.events[0]
    assert est.t0 == pytest.approx(nxt.t[0]) and est.phase == 'coarse'
    for _ in range(15):
        est.update_sample(m.block(100))
    assert np.isfinite(est.platform_azimuth[0]) and est.azimuth_sigma[0] < 1.0 * DEG


def test_a_run_is_the_same_in_any_batch():
    p, ap = grade('tactical')
    runs = population(p, 5, seed=9)
    many, _ = run_strapdown(runs, ap, METHODS, 120.0)
    one, _ = run_strapdown(runs[2:3], ap, METHODS, 120.0)
    for a, b in zip(many, one):
        assert np.array_equal(a.heading[:, 2], b.heading[:, 0], equal_nan=True)
        assert np.array_equal(a.sigma[:, 2], b.sigma[:, 0])


