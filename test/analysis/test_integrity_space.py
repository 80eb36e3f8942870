"""Integrity over the parameter space (DESIGN.md section 7), searched, not listed.

A Hypothesis search draws points from the schema's own ranges
(``analysis.integrity.integrity_space.points``: latitude, drifts, noise levels, swing amplitude and
period against the step, loop gains, tau, indexing error, initial tilt and azimuth, the
turn schedule, settings told right and wrong, input faults) and runs each for its method:
no published heading may be more than 4 of its own sigmas off.  The search is
derandomised (the same points every run); ``bench/integrity_search.py`` runs it wide.
What a search found is kept below as a named regression case, with what it was.
"""
import pytest
from hypothesis import HealthCheck, Phase, given, settings

from gyrocompass_ros.analysis.integrity.integrity import MULTI, Case
from gyrocompass_ros.analysis.integrity.integrity_space import DOMAIN, case_from_name, check, points

pytestmark = pytest.mark.slow


# no shrinking in CI (it can take minutes): a failure prints the point as drawn;
# bench/integrity_search.py --shrink finds its simplest form
@settings(max_examples=100, deadline=None, database=None, derandomize=True,
          phases=[Phase.explicit, Phase.generate], report_multiple_bugs=False,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(points())
@pytest.mark.xfail(strict=False, reason='issue 19 is open: the search still finds points beyond 4 sigma (a '
                   'turn beginning in a gap while the vehicle swings near the Nyquist rate, nearly '
                   'noise-free readings, double on a free platform at the equator); '
                   'bench/integrity_search.py prints them')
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
     'turn detector (half the slew rate, 2.5 deg/s) takes for a turn; a turn nobody asked for now publishes '
     'the heading as unknown'),
]
REGRESSIONS += [
    ('kalman_two_position', Case('slew 63 deg/s: a turn of 6 steps', {'slew_rate_deg_s': 63.0}),
     'found by the search (9-20 sigma from 40 deg/s up): one RK4 step of the simulator rotated the tilt by '
     'a polynomial of the angle (7 % short at 90 deg a step), so the simulated truth itself was off; the '
     'platform is now integrated in sub-steps of at most 2 deg of rotation'),
    ('kalman_two_position', Case('forged gimbal reading, first of its stamp', fault='forged'),
     'issue 19 class 5: whichever message carried a stamp first won; a stamp read twice drops its sample'),
    ('double', Case('forged gimbal reading 3 steps ahead', fault='forged_future'), 'issue 19 class 5'),
]
OPEN = [
    ('double', Case('initial azimuth error 10 deg', {'initial_azimuth_error_deg': 10.0}),
     'issue 19 class 3: the fit takes the Earth rate as fixed in platform axes while the loop pulls a 10 deg '
     'azimuth error in (about 60% of runs misleading); open'),
    (*case_from_name(
        'kalman_two_position: '
        'latitude_deg=1.0, initial_tilt_x_deg=1.0635348537378793, initial_tilt_y_deg=8.38426743368785, in'
        'itial_azimuth_error_deg=-5.74048508416661, drift_x_deg_h=8.586131377197893e-14, drift_y_deg_h=9.'
        '910723313624006e-195, drift_z_deg_h=-0.7967783394509121, random_drift_sigma_deg_h=0.017712903286'
        '08115, random_drift_mu_per_s=0.0001, accel_bias_g=-0.0, k_u=433.88200339537366, k_n_m_s=20000.0,'
        ' tilt_noise_rad=2.2685367678831098e-07, velocity_noise_m_s=0.0, gimbal_noise_arcmin=0.0, swing_a'
        'mplitude_deg=0.04145755812722874, swing_period_s=0.2083884160772378, azimuth_stabilisation_tau_s'
        '=72.87722223486111, azimuth_free=False, indexing_error_arcmin=1.299826056401159, slew_rate_deg_s'
        '=5.0, step_s=1.0, align.drift_prior_deg_h=0.008014232840406388, align.accel_bias_prior_g=1e-07, '
        'align.drift_z_deg_h=-0.2788724188078192, align.index_time_s=182.0, align.index_count=5, align.in'
        "dex_period_s=74.39900794710292, fault='gap_turn_start'"),
     'found by the search (5 sigma): a levelling loop of damping ratio 0.06 (k_u 434, k_n 2e4) with a gap '
     'at the turn start; damped (k_n 2e5) it is honest; open: the search draws damping ratios 0.2-2'),
    (*case_from_name(
        'kalman: '
        'latitude_deg=-71.12721434338727, initial_tilt_x_deg=-1.401298464324817e-45, initial_tilt_y_deg=9'
        '.261875341950944, initial_azimuth_error_deg=1.9274651135694238, drift_x_deg_h=3.5761624993976152'
        'e-06, drift_y_deg_h=1e-05, drift_z_deg_h=1.0, random_drift_sigma_deg_h=0.0, random_drift_mu_per_'
        's=0.0001, accel_bias_g=-0.0, k_u=50.0, tilt_noise_rad=0.0, velocity_noise_m_s=1.0, gimbal_noise_'
        'arcmin=1.0, swing_amplitude_deg=0.0, swing_period_s=75.11246229891157, azimuth_stabilisation_tau'
        '_s=5.0, azimuth_free=False, indexing_error_arcmin=10.18219938135304, slew_rate_deg_s=5.0, step_s'
        '=0.25, k_n_m_s=75170.61770710874, align.drift_prior_deg_h=0.003, align.accel_bias_prior_g=1e-07,'
        ' align.drift_z_deg_h=1.0, align.index_time_s=20.0, align.index_count=1, align.index_period_s=66.'
        '25'),
     'found by the search (4.5 sigma): the one-position filter, told a 0.003 deg/h drift prior, on a 9 deg '
     'tilt levelled by a slow loop (k_u 50) at latitude -71; open: the search covers double and the '
     'two-position filter'),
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
