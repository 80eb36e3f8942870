"""Integrity over the parameter space (DESIGN.md section 7), searched, not listed.

A Hypothesis search draws points from the schema's own ranges
(``analysis.integrity_space.points``: latitude, drifts, noise levels, swing amplitude and
period against the step, loop gains, tau, indexing error, initial tilt and azimuth, the
turn schedule, settings told right and wrong, input faults) and runs each for its method:
no published heading may be more than 4 of its own sigmas off.  The search is
derandomised (the same points every run); ``bench/integrity_search.py`` runs it wide.
What a search found is kept below as a named regression case, with what it was.
"""
import pytest
from hypothesis import HealthCheck, Phase, given, settings

from gyrocompass_ros.analysis.integrity import MULTI, Case
from gyrocompass_ros.analysis.integrity_space import DOMAIN, case_from_name, check, points

pytestmark = pytest.mark.slow


# no shrinking in CI (it can take minutes): a failure prints the point as drawn;
# bench/integrity_search.py --shrink finds its simplest form
@settings(max_examples=100, deadline=None, database=None, derandomize=True,
          phases=[Phase.explicit, Phase.generate], report_multiple_bugs=False,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(points())
def test_no_misleading_heading_anywhere_the_search_reaches(point):
    method, case = point
    r = check(method, case, n_runs=6, duration_s=600.0)
    assert r.misleading == 0, f'{r.misleading}/{r.runs} runs misleading, worst {r.worst_ratio:.1f} sigma ' \
                              f'{r.worst}: {case.name}'


NOISELESS = dict(tilt_noise_rad=0.0, velocity_noise_m_s=0.0, gimbal_noise_arcmin=0.0,
                 random_drift_sigma_deg_h=0.0, swing_amplitude_deg=0.0, indexing_error_arcmin=0.0,
                 drift_x_deg_h=0.0, drift_y_deg_h=0.0, drift_z_deg_h=0.0, accel_bias_g=0.0,
                 initial_tilt_x_deg=0.0, initial_tilt_y_deg=0.0)
# (method, case, why it is here)
REGRESSIONS = [
    ('kalman_two_position', Case('noise-free platform, slow loop', {**NOISELESS, 'k_u': 50.0, 'k_n_m_s': 2e4,
                                                                     'latitude_deg': 11.4, 'step_s': 0.25}),
     'found by the search: sigma collapsed to 0 with the readings noise-free (15 sigma); the filters now '
     "assume at least their linear model's fidelity"),
    ('double', Case('noise-free platform, short positions', {**NOISELESS, 'k_u': 50.0, 'k_n_m_s': 2e4,
                                                              'latitude_deg': 0.0, 'step_s': 0.25},
                    {'position1_time_s': 120.0, 'position2_time_s': 120.0, 'window_s': 10.0}),
     'found by the search: 107 sigma, as above'),
    ('kalman_two_position', Case('tilt noise 0, velocity noise 1 m/s, azimuth drift 61 deg/h',
                                 {'latitude_deg': -36.2, 'initial_tilt_x_deg': 4.0,
                                  'initial_tilt_y_deg': -8.3, 'drift_y_deg_h': 2.7, 'drift_z_deg_h': 61.1,
                                  'random_drift_sigma_deg_h': 0.0, 'tilt_noise_rad': 0.0,
                                  'velocity_noise_m_s': 1.0, 'gimbal_noise_arcmin': 0.0,
                                  'swing_amplitude_deg': 0.0, 'indexing_error_arcmin': 28.0, 'k_u': 65.3,
                                  'k_n_m_s': 1.6e5}, {'drift_prior_deg_h': 1.67}),
     'found by the search: 13364 sigma (a noise-free tilt reading)'),
    ('kalman_two_position', Case('swing 1.5 s (3 samples), latitude 45', {'latitude_deg': 45.0,
                                                                          'swing_amplitude_deg': 0.5,
                                                                          'swing_period_s': 1.5}),
     'issue 19 class 1: 41/100 misleading; the platform motion between readings is now exact'),
    ('kalman_two_position', Case('noise-free platform tilted 6.9 deg, slow loop',
                                 {**NOISELESS, 'initial_tilt_x_deg': 6.88, 'k_u': 50.0, 'k_n_m_s': 2e4,
                                  'latitude_deg': 0.0, 'step_s': 0.25, 'azimuth_stabilisation_tau_s': 5.0},
                                 {'drift_prior_deg_h': 0.0056, 'index_time_s': 20.0}),
     'found by the search: 5.5 sigma at a sigma of 4e-5 deg; the heading sigma now holds the model fidelity '
     '(1e-3 deg)'),
    ('double', Case('angle sensor noise 2 arcmin', {'gimbal_noise_arcmin': 2.0}),
     "issue 19 class 2: the reading's noise was missing from the heading's sigma"),
    ('double', Case('latitude 45 told 60', {'latitude_deg': 45.0}, {'latitude_deg': 60.0}),
     'issue 19 class 6: |u| contradicts the told latitude; published as unknown'),
    ('kalman_two_position', Case('latitude 45 told 60, multi-position', {'latitude_deg': 45.0},
                                 {'latitude_deg': 60.0, **MULTI}), 'issue 19 class 6'),
]
OPEN = [
    ('double', Case('initial azimuth error 10 deg', {'initial_azimuth_error_deg': 10.0}),
     'issue 19 class 3: the fit takes the Earth rate as fixed in platform axes while the loop pulls a 10 deg '
     'azimuth error in (about 60% of runs misleading); open'),
    (*case_from_name(
        'kalman_two_position: '
        'latitude_deg=58.873384593934446, initial_tilt_x_deg=8.206077191298956, initial_tilt_y_deg=0.7095'
        '532434839154, initial_azimuth_error_deg=2.8329499162280056, drift_x_deg_h=-8.426148749153034, dr'
        'ift_y_deg_h=2.4410747035428135e-44, drift_z_deg_h=1.0, random_drift_sigma_deg_h=0.0, random_drif'
        't_mu_per_s=0.0001, accel_bias_g=0.0, k_u=680.6908554364936, k_n_m_s=20000.0, tilt_noise_rad=0.0,'
        ' velocity_noise_m_s=0.0, gimbal_noise_arcmin=0.00104750992447288, swing_amplitude_deg=0.11041866'
        '559374455, swing_period_s=0.15, azimuth_stabilisation_tau_s=5.000000000000001, azimuth_free=Fals'
        'e, indexing_error_arcmin=0.0, slew_rate_deg_s=5.0, step_s=0.25, align.drift_prior_deg_h=5.978801'
        '175039472, align.accel_bias_prior_g=1e-07, align.drift_z_deg_h=1.6203624905040184, align.index_t'
        "ime_s=20.0, align.index_count=1, align.index_period_s=143.03244891656115, fault='duplicate'"),
     'found by the search (65 sigma): a 0.11 deg swing at 0.15 s moves the gimbal at 4.6 deg/s, which the '
     'turn detector (half the slew rate, 2.5 deg/s) takes for a turn; open: the search keeps the swing below '
     'a quarter of the slew rate, and so the pull-in of an initial azimuth error'),
    ('kalman_two_position', Case('azimuth drift 1 deg/h told 0.3', {'drift_z_deg_h': 1.0},
                                 {'drift_z_deg_h': 0.3}),
     'issue 19 class 4: a mis-told azimuth drift is neither flagged nor covered (a few % of runs); open'),
]


@pytest.mark.parametrize('method, case, why', REGRESSIONS, ids=[f'{m}: {c.name}' for m, c, _ in REGRESSIONS])
def test_regression_cases(method, case, why):
    r = check(method, case, n_runs=20, duration_s=900.0)
    assert r.misleading == 0, f'{why}: {r.misleading}/{r.runs} misleading, worst {r.worst_ratio:.1f} sigma'


@pytest.mark.parametrize('method, case, why', OPEN, ids=[f'{m}: {c.name[:60]}' for m, c, _ in OPEN])
def test_open_cases_still_fail(method, case, why):
    """Known gaps of the guarantee, kept visible: when one is fixed, move it to REGRESSIONS.
    (A found point is run as the search ran it: 6 runs of 600 s.)"""
    found = '=' in case.name
    r = check(method, case, n_runs=6 if found else 150, duration_s=600.0 if found else 900.0)
    if r.misleading == 0:
        pytest.fail(f'fixed? {why}: 0/{r.runs} misleading now')
    pytest.xfail(why)


def test_the_domain_says_why_it_narrows_the_schema():
    from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
    for name, ((lo, hi), _why) in DOMAIN.items():
        schema = PlatformParams if name in PlatformParams.field_map() else AlignmentParams
        meta = schema.field_map()[name].metadata
        assert meta['min'] <= lo < hi <= meta['max'], name
