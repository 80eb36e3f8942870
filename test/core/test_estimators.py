"""Estimators against the platform model: observability, paper case, honesty. No ROS."""
import numpy as np
import pytest

from gyrocompass_ros.core import kalman_model as km
from gyrocompass_ros.core.angles import wrap_pi
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import run_alignment
from gyrocompass_ros.core.units import DEG, DEG_PER_H, EARTH_RATE

HEADINGS = (0.0, 30.0, 135.0, 250.0)


@pytest.fixture(scope='module')
def traces():
    """Every method over the paper case at four vehicle headings (one batch each)."""
    runs = [PlatformParams(vehicle_heading_deg=h) for h in HEADINGS]
    out = {}
    for method in ('double', 'kalman_two_position', 'kalman'):
        est = make_estimator(AlignmentParams(), len(runs), method)
        out[method] = run_alignment(PlatformModel(runs), est, 900.0)
    return out


@pytest.mark.parametrize('case, rank', [('paper', 10), ('consistent', 8), ('two_position', 10)])
def test_observability_rank(case, rank):
    r, sv = km.observability(AlignmentParams(), case)
    assert r == rank
    if rank < 10:                       # a clean null space, not a numerical accident
        assert sv[rank] < 1e-12 * sv[0] and sv[rank - 1] > 1e-6 * sv[0]


def test_consistent_null_space_is_heading_vs_east_drift():
    """The unobservable directions of one position pair u_xi with ebar_x and u_eta with ebar_y."""
    p = AlignmentParams()
    A = km.state_matrix(p, 'consistent')
    x = np.zeros(10)
    x[4] = x[6] = 1.0                 # u_xi and ebar_x up together: the tilt rate is unchanged
    assert np.allclose(A @ x, 0.0)


def test_double_gyrocompassing_paper_case(traces):
    """Heading from the difference, drifts from the half-sums (channels per eq. 1)."""
    tr, truth = traces['double']
    err = np.abs(tr.error[-1]) / DEG
    # the levelling transient (not gone at 540 s with the paper's gains) is fitted, not
    # averaged: every course within the paper's 0.1 deg, and within 3 sigma
    assert np.all(err <= 0.1)
    assert np.all(np.abs(tr.error[-1]) <= 3 * tr.sigma[-1])
    drift_err = np.abs(tr.drift[-1] - truth.drift[-1][:, :2]) / DEG_PER_H
    assert np.all(drift_err <= 0.02)                     # deg/h, of 3 deg/h
    assert tr.t[-1] <= 900.0


def test_two_position_kalman_beats_double(traces):
    """At the four courses (the paper case, seed 1): within 0.12 deg from 2 to 5 min,
    within 3 sigma throughout (later the azimuth drift's uncertainty walks the heading,
    and sigma grows with it), and an answer long before double gyrocompassing has one."""
    tr, _ = traces['kalman_two_position']
    late = (tr.t >= 120.0) & (tr.t <= 300.0)
    assert np.all(np.abs(tr.error[late]) <= 0.12 * DEG)
    assert np.all(np.abs(tr.error[tr.t >= 60.0]) <= 3 * tr.sigma[tr.t >= 60.0])
    double, _ = traces['double']
    assert np.all(np.isnan(double.heading[tr.t <= 300.0]))    # double has no answer yet


def test_two_position_kalman_95th_percentile_within_a_tenth_in_two_minutes():
    """64 runs, random courses and noise: p95 |error| <= 0.1 deg at 2 min and after."""
    from gyrocompass_ros.analysis.montecarlo.runs import scenario
    runs = scenario(PlatformParams(), 64, seed=11)
    tr, _ = run_alignment(PlatformModel(runs), make_estimator(AlignmentParams(), 64), 400.0, record_every=20)
    late = tr.t >= 120.0
    assert np.all(np.percentile(np.abs(tr.error[late]), 95, axis=1) <= 0.1 * DEG)


def test_single_position_consistent_kalman_is_honest(traces):
    """Its sigma never falls below the east-drift floor; its error stays inside 3 sigma."""
    tr, _ = traces['kalman']
    p = AlignmentParams()
    floor = np.arctan(p.drift_prior_deg_h / (EARTH_RATE / DEG_PER_H * np.cos(p.latitude_deg * DEG)))
    late = tr.t >= 60.0
    assert np.all(tr.sigma[late] >= 0.5 * floor)
    assert np.all(np.abs(tr.error[late]) <= 3 * tr.sigma[late])


@pytest.mark.parametrize('method', ['kalman_two_position', 'kalman', 'double'])
def test_batch_equals_single_runs(method):
    """Every run has its own covariance: run i of a batch is the single run, to rounding."""
    runs = [PlatformParams(vehicle_heading_deg=h, seed=i) for i, h in enumerate(HEADINGS)]
    p = AlignmentParams(position1_time_s=60.0, position2_time_s=60.0)
    batch, _ = run_alignment(PlatformModel(runs), make_estimator(p, 4, method), 200.0)
    for i, r in enumerate(runs):
        one, _ = run_alignment(PlatformModel(r), make_estimator(p, 1, method), 200.0)
        np.testing.assert_allclose(batch.heading[:, i], one.heading[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.sigma[:, i], one.sigma[:, 0], rtol=1e-9)


@pytest.mark.parametrize('turn_at', [5.0, 200.0])
def test_double_refuses_a_turn_before_its_window_is_full_and_uses_the_last_window(turn_at):
    """A turn at 5 s leaves no window: no heading. At 200 s the window is the last 30 s."""
    p = AlignmentParams(position2_time_s=340.0)
    model = PlatformModel(PlatformParams())
    est = make_estimator(p, 1, 'double')
    for k in range(int((turn_at + 18 + 340 + 5) / 0.5)):
        s = model.sample()
        est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
        if abs(s.t - turn_at) < 1e-9:
            model.command_index()
        model.step()
    if turn_at < p.window_s:
        assert est.phase == 'failed' and np.all(np.isnan(est.platform_azimuth))
        assert np.all(est.azimuth_sigma >= np.pi)
    else:
        assert est.phase == 'done' and est.w1.n == int(p.window_s / p.step_s)
        err = np.abs(wrap_pi(est.heading(s.gimbal_angle) - s.vehicle_heading)) / DEG
        assert np.all(err <= 3 * est.azimuth_sigma / DEG)   # an early turn: worse, and it says so


def test_nis_bound_is_scipy_chi2_ppf_bit_for_bit():
    """The monitor's bound comes from scipy.special (scipy.stats costs a node half a second
    to import); it must be chi2.ppf's value exactly."""
    from scipy.stats import chi2

    from gyrocompass_ros.core.estimators.kalman import _nis_bound

    for confidence in (0.95, 0.999):
        for dof in (1, 2, 4, 60, 120, 121, 240, 7200, 10**5):
            assert _nis_bound(confidence, dof) == float(chi2.ppf(confidence, dof) / dof)
