"""The accuracy limit (covariance analysis of the consistent model): closed forms and monotonicity."""
import numpy as np
import pytest

from gyrocompass_ros.core import limit
from gyrocompass_ros.core.params import AlignmentParams
from gyrocompass_ros.core.units import DEG, DEG_PER_H, EARTH_RATE

P = AlignmentParams()


def test_filter_sigma_is_the_least_squares_line_fit():
    """Two states (position, velocity), position measured: with a diffuse prior the filter's
    sigma of the current position is the straight-line fit's, r (1/N + (t_N - t_mean)^2 / Stt)."""
    h, r, n = 0.5, 0.3 ** 2, 200
    F = np.array([[1.0, h], [0.0, 1.0]])
    sig = limit.filter_sigma(np.diag([1e6, 1e6]), lambda k: (F, np.zeros((2, 2)), None),
                             np.eye(1, 2), np.array([[r]]), lambda k: np.array([1.0, 0.0]), n)
    for N in (10, 50, n + 1):
        t = np.arange(N) * h
        want = np.sqrt(r * (1 / N + (t[-1] - t.mean()) ** 2 / np.sum((t - t.mean()) ** 2)))
        assert sig[N - 1] == pytest.approx(want, rel=1e-6)


def test_one_position_is_the_east_drift_floor():
    """Before the turn only f = ebar - u is seen: the heading's sigma is the prior's split,
    d / sqrt(u_N^2 + d^2) rad for drift prior d and Earth-rate prior u_N."""
    t, s = limit.heading_sigma(P, [600.0], duration_s=600.0)
    u_n = EARTH_RATE * np.cos(P.latitude_deg * DEG)
    d = P.drift_prior_deg_h * DEG_PER_H
    assert s[-1] == pytest.approx(d / np.hypot(u_n, d), rel=1e-4)


def test_sigma_does_not_depend_on_the_heading():
    a = limit.heading_sigma(P, [40.0, 300.0], duration_s=400.0)[1]
    b = limit.heading_sigma(P, [40.0, 300.0], duration_s=400.0, heading_deg=137.0)[1]
    np.testing.assert_allclose(a, b, rtol=1e-6)


@pytest.mark.parametrize('indexing', [False, True])
def test_sigma_never_grows_between_turns(indexing):
    turns = [40.0, 200.0, 400.0]
    t, s = limit.heading_sigma(P, turns, indexing=indexing)
    n_turn = 18.0
    inside = np.ones(t.size, bool)
    for a in turns:
        inside &= ~((t > a) & (t <= a + n_turn))
    inside[1:] &= inside[:-1]
    d = np.diff(s)[inside[1:]]
    assert np.all(d <= 1e-12 * s[1:][inside[1:]])


def test_more_turns_never_hurt_without_indexing_error():
    """Without servo errors a turn only adds information: sigma at 15 min is non-increasing
    in the number of turns (the schedule's prefix kept), 0.022 deg with one at 40 s."""
    schedule = [40.0, 200.0, 400.0, 600.0]
    final = [limit.heading_sigma(P, schedule[:k], indexing=False)[1][-1] for k in range(1, 5)]
    assert np.all(np.diff(final) <= 0.0)
    assert final[-1] < 0.5 * final[0]
    assert 0.015 <= final[0] / DEG <= 0.03


def test_indexing_error_costs_and_scales():
    """Each turn's servo error adds uncertainty: more with a larger bound."""
    s = [limit.heading_sigma(P.replace(indexing_error_arcmin=a), [40.0])[1][-1]
         for a in (0.0, 1.0, 3.5, 10.0)]
    assert np.all(np.diff(s) > 0)
    no = limit.heading_sigma(P, [40.0], indexing=False)[1][-1]
    assert s[0] == pytest.approx(no)


def test_overlapping_turns_are_refused():
    with pytest.raises(ValueError, match='overlap'):
        limit.heading_sigma(P, [40.0, 50.0])


def test_study_limit_is_the_montecarlo_hook():
    """montecarlo --limit gyrocompass_ros.core.limit:study_limit: the limit per method."""
    from gyrocompass_ros.core.limit import study_limit
    two = study_limit({}, 'kalman_two_position', 900.0)
    assert 0.005 < two < 0.1
    assert study_limit({'indexing_error_arcmin': 0.0}, 'kalman_two_position', 900.0) < two
    # the multi-position schedule's turns hold the walk of the unknown azimuth drift back
    assert study_limit({'index_count': 5}, 'kalman_two_position', 900.0) < 0.5 * two
    assert study_limit({}, 'kalman', 900.0) is None


def test_a_tiny_azimuth_drift_is_the_known_motion():
    """An azimuth-drift state whose prior is ~0 changes nothing (level and settled)."""
    q = P.replace(azimuth_drift_deg_h=1e-7, drift_z_deg_h=0.0)
    a = limit.heading_sigma(q, [40.0, 300.0], 600.0)[1]
    b = limit.heading_sigma(q, [40.0, 300.0], 600.0, azimuth_drift=True)[1]
    np.testing.assert_allclose(a, b, rtol=1e-5)


def test_an_unknown_azimuth_drift_walks_the_heading_after_the_last_turn():
    """After the turn sigma grows with the azimuth drift's prior d at about d t (it is barely
    observable from the Earth rate's slow rotation), never faster."""
    t, s = limit.heading_sigma(P, [40.0], 900.0, azimuth_drift=True)
    t0, s0 = limit.heading_sigma(P, [40.0], 900.0)
    d = P.azimuth_drift_deg_h * DEG_PER_H
    k = (t >= 120.0)
    assert np.all(np.diff(s[k]) > 0)                                   # it walks
    walk = np.sqrt(np.maximum(s[k] ** 2 - s0[k] ** 2, 0.0))
    assert np.all(walk <= d * t[k] * 1.01)                             # no faster than the prior's
    assert walk[-1] > 0.5 * d * (t[k][-1] - 120.0)


def test_a_turn_while_tilted_tells_more_at_some_headings():
    """Linearised about the levelling from a 2 deg tilt, the turn at 40 s reveals its servo
    error through the tilt's rotation: with the motion known its RMS over headings is below the
    level case's; it depends on the heading (the tilt's coupling into the azimuth channel
    does)."""
    tilt = (2 * DEG, 2 * DEG)
    level = limit.heading_sigma(P, [40.0], 300.0)[1][-1]
    tilted = [limit.heading_sigma(P, [40.0], 300.0, heading_deg=h, initial_tilt_rad=tilt)[1][-1]
              for h in (0.0, 90.0, 180.0, 270.0)]
    assert np.sqrt(np.mean(np.square(tilted))) < level
    assert max(tilted) - min(tilted) > 1e-3 * level
    t, s = limit.sigma_over_headings(P, [40.0], 300.0, n_headings=4, initial_tilt_rad=tilt)
    assert s[-1] == pytest.approx(np.sqrt(np.mean(np.square(tilted))), rel=1e-12)


def test_an_unknown_start_error_adds_its_variance_before_the_first_turn():
    """Before any turn the start position's error enters only the heading: its variance adds
    (bound^2 / 3, uniform); after the turn it is partly seen, and never helps."""
    a = limit.heading_sigma(P, [300.0], 600.0)[1]
    b = limit.heading_sigma(P, [300.0], 600.0, start_error=True)[1]
    var = (P.indexing_error_arcmin * DEG / 60) ** 2 / 3
    np.testing.assert_allclose(b[:600] ** 2, a[:600] ** 2 + var, rtol=1e-9)
    assert np.all(b >= a * (1 - 1e-12))


def test_the_parked_vehicle_makes_the_azimuth_drift_known():
    """Closed form of the parked model's limit: a parked vehicle's gimbal reading shows the
    platform's azimuth motion, so with the azimuth drift unknown the limit is that of the
    motion known (after the turn, equal to rounding); not parked, the unknown drift walks it.  A wandering
    heading (vehicle_wander_deg_rt_h) gives back part of the walk."""
    p = AlignmentParams()
    kw = dict(start_error=True)
    known = limit.heading_sigma(p, [40.0], 900.0, azimuth_drift=False, **kw)[1]
    parked = limit.heading_sigma(p, [40.0], 900.0, azimuth_drift=True, parked=True, **kw)[1]
    free = limit.heading_sigma(p, [40.0], 900.0, azimuth_drift=True, **kw)[1]
    after = slice(int(120.0 / p.step_s), None)          # after the turn (before it, the reading helps)
    np.testing.assert_allclose(parked[after], known[after], rtol=2e-3)
    assert free[-1] > 1.5 * parked[-1]
    wander = limit.heading_sigma(p.replace(vehicle_wander_deg_rt_h=1.0), [40.0], 900.0, azimuth_drift=True,
                                 parked=True, **kw)[1]
    assert parked[-1] < wander[-1] < free[-1]
