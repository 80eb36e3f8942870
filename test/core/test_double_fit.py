"""Double gyrocompassing with the fitted loop response: accuracy, honest sigma, missing samples.

Statistical tests over a few hundred runs with random headings and swing phases (fixed
seeds), asserted against the paper's 0.1 deg and against the estimator's own sigma
(NEES inside its chi-square bounds); the 1000-run figures are in bench/bench_accuracy.py.
"""
import numpy as np
import pytest

from gyrocompass_ros.analysis.montecarlo import stats
from gyrocompass_ros.analysis.montecarlo.accuracy import PhasedPlatform, double_study
from gyrocompass_ros.core.double_fit import PositionFit, SwingTracker
from gyrocompass_ros.core.angles import wrap_pi
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import run_alignment
from gyrocompass_ros.core.units import DEG

N_RUNS = 200


@pytest.fixture(scope='module')
def paper():
    return double_study(n=N_RUNS, seed=1, modes=('fit', 'window'))


def test_fit_meets_the_paper_in_15_minutes_and_its_sigma_is_honest(paper):
    fit, window = paper['fit'].at(900.0), paper['window'].at(900.0)
    lo, hi = stats.nees_bounds(N_RUNS)
    assert fit['answered'] == 1.0
    assert fit['p95_deg'] <= 0.1                          # the paper's claim, over random headings
    assert lo <= fit['nees'] <= hi
    assert window['p95_deg'] > 1.5 * fit['p95_deg']      # the window mean carries the transient
    assert lo <= window['nees'] <= hi                     # ... and its sigma says how much


@pytest.mark.parametrize('physics, knows', [
    (dict(random_drift_sigma_deg_h=0.05), dict(random_drift_sigma_deg_h=0.05)),
    (dict(swing_amplitude_deg=3.0), {}),
    (dict(latitude_deg=30.0), dict(latitude_deg=30.0)),
    (dict(latitude_deg=80.0), dict(latitude_deg=80.0)),
    (dict(indexing_error_arcmin=10.0), dict(indexing_error_arcmin=10.0)),
    (dict(swing_amplitude_deg=3.0, swing_period_s=60.0), {}),
    (dict(azimuth_free=True), dict(azimuth_free=True)),
], ids=['drift0.05', 'swing3', 'lat30', 'lat80', 'index10', 'slow_swing3', 'free'])
def test_sigma_is_honest_off_the_paper_case(physics, knows):
    """The sigma comes from the physics, not from factors fitted to the paper case."""
    n = 150
    s = double_study(PlatformParams(**physics), n=n, seed=2, **knows)['fit'].at(900.0)
    lo, hi = stats.nees_bounds(n)
    assert s['answered'] == 1.0 and lo <= s['nees'] <= hi, s


def test_noise_free_fit_recovers_the_steady_state_closed_form():
    """No noise, no random drift, no swing: the fit's forcing gives the steady V of eq. 1
    (Vx -> R(u_eta - ey), Vy -> R(ex - u_xi)) long before the loop has settled."""
    pp = PlatformParams(tilt_noise_rad=0.0, velocity_noise_m_s=0.0, random_drift_sigma_deg_h=0.0,
                        swing_amplitude_deg=0.0, gimbal_noise_arcmin=0.0, accel_bias_g=0.0,
                        drift_z_deg_h=0.0, vehicle_heading_deg=70.0)
    model = PlatformModel(pp)
    fit = PositionFit(AlignmentParams(random_drift_sigma_deg_h=0.0), 1)
    for _ in range(400):                                # 200 s: the transient is still ~4 %
        s = model.sample()
        fit.update(s.t, s.tilt, s.velocity, None)
        model.step()
    steady = model.steady_velocity()
    assert np.abs(steady[0] - model.sample().true_velocity[0]).max() > 1.0     # not settled yet
    # to 1e-2 m/s (0.001 deg of heading): the tilt transient still couples into the azimuth
    # (az' = u_eta ax - u_xi ay, ~4e-5 rad under tau), which the closed form leaves out
    np.testing.assert_allclose(fit.steady_velocity(), steady, atol=1e-2)


@pytest.mark.parametrize('free', [False, True], ids=['held', 'free'])
def test_noise_free_double_follows_the_platforms_own_azimuth_motion(free):
    """No noise, swing, indexing error or azimuth drift: the platform still turns, by the
    tilt's coupling into its azimuth channel (``az' = u_eta ax - u_xi ay + ...``; under the
    loop the gimbal reading's rate less that coupling, free the coupling alone), and the
    levelling transient's 2 deg tilt turns with it.  The fit models that motion, so the
    two-position heading is exact to 1e-3 deg (turning the tilt by the loop's whole commanded
    rate, as before the simulator turned the tilt with the platform, left 1.4e-3 deg)."""
    quiet = dict(random_drift_sigma_deg_h=0.0, indexing_error_arcmin=0.0, azimuth_free=free)
    runs = [PlatformParams(tilt_noise_rad=0.0, velocity_noise_m_s=0.0, swing_amplitude_deg=0.0,
                           gimbal_noise_arcmin=0.0, accel_bias_g=0.0, drift_z_deg_h=0.0,
                           vehicle_heading_deg=h, **quiet) for h in (0.0, 70.0, 160.0, 250.0, 330.0)]
    trace, _ = run_alignment(PlatformModel(runs),
                             make_estimator(AlignmentParams(method='double', **quiet), 5),
                             900.0, record_every=20)
    assert np.all(np.abs(trace.error[-1]) <= 1e-3 * DEG), trace.error[-1] / DEG


def test_swing_tracker_follows_the_platform_residual():
    """The loop's motion integrated from the gimbal reading is the platform's swing residual."""
    model = PlatformModel(PlatformParams(swing_amplitude_deg=3.0))
    tr = SwingTracker(30.0, 0.5, 1)
    truth, got = [], []
    for k in range(1200):
        s = model.sample()
        tr.update(0.5 if k else 0.0, s.gimbal_angle, 0.0)
        truth.append(s.platform_azimuth[0])
        got.append(tr.residual[0])
        model.step()
    truth = np.array(truth) - np.convolve(truth, np.ones(200) / 200, 'same')
    got = np.array(got)
    late = slice(400, 1000)
    assert np.std(truth[late] - got[late]) < 0.05 * np.std(truth[late])


@pytest.mark.parametrize('period_s', [8.0, 1.5, 0.75, 0.3, 0.5])
def test_the_loops_motion_between_readings_is_known_exactly(period_s):
    """The azimuth loop is digital: between two readings the platform turns by the first
    one's command, whatever the vehicle swing does between them (three samples per
    period, one aliased to it, one at the sample rate)."""
    level = dict(initial_tilt_x_deg=0.0, initial_tilt_y_deg=0.0, drift_z_deg_h=0.0, drift_x_deg_h=0.0,
                 drift_y_deg_h=0.0, random_drift_sigma_deg_h=0.0, accel_bias_g=0.0, tilt_noise_rad=0.0)
    model = PlatformModel(PlatformParams(swing_amplitude_deg=2.0, swing_period_s=period_s,
                                         swing_phase_deg=17.0, **level))
    tr = SwingTracker(30.0, 0.5, 1)
    prev = None
    worst = 0.0
    for k in range(400):
        s = model.sample()
        step = tr.update(0.5 if k else 0.0, s.gimbal_angle, 0.0)
        if prev is not None:
            worst = max(worst, abs(float(s.platform_azimuth[0] - prev - step[0])))
        prev = s.platform_azimuth[0]
        model.step()
    # the tilt is level and the drifts zero, so the loop is (nearly) the only motion: the
    # rest is the levelled tilt's coupling with the Earth rate (a trapezoid of the swing
    # would be 1e-5 rad off here)
    assert worst < 1e-10


def _run(p, runs, phases, keep):
    """Feed the samples ``keep(t)`` selects; return the final heading error and sigma."""
    model = PhasedPlatform(runs, phases)
    est = make_estimator(p, len(runs), 'double')
    for k in range(int(900 / 0.5) + 1):
        s = model.sample()
        if keep(s.t):
            est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
        if est.wants_index():
            model.command_index()
        model.step()
    return est, wrap_pi(est.heading(s.gimbal_angle) - s.vehicle_heading)


def test_missing_samples_widen_sigma_but_do_not_mislead():
    """A third of the samples lost at random (time from stamps): still within 3 sigma, the
    unseen motion of the gaps in sigma (0.18 deg instead of 0.034); a gap over a window
    gives no heading, and says why."""
    rng = np.random.default_rng(3)
    runs = [PlatformParams(vehicle_heading_deg=h, seed=i) for i, h in enumerate((10.0, 100.0, 200.0, 300.0))]
    phases = rng.uniform(0, 2 * np.pi, 4)
    drop = set(np.flatnonzero(rng.random(1801) < 0.33))
    est, err = _run(AlignmentParams(method='double'), runs, phases, lambda t: round(t / 0.5) not in drop)
    assert est.phase == 'done'
    assert np.all(np.abs(err) <= 3 * est.azimuth_sigma) and np.all(np.abs(err) <= 0.15 * DEG)
    # the last 25 s before the turn missing: position 1's window is too thin to trust
    est, _ = _run(AlignmentParams(method='double', double_estimate='window'), runs, phases,
                  lambda t: not 515.0 < t <= 540.0)
    assert est.phase == 'failed' and 'window 1' in est.failure
    assert np.all(np.isnan(est.platform_azimuth)) and np.all(est.azimuth_sigma >= np.pi)


@pytest.mark.parametrize('mode', ['window', 'fit'])
def test_an_early_turn_never_gives_a_confident_wrong_heading(mode):
    """A turn at 120 s: the window mean is still full of the levelling transient (errors of
    tens of degrees) and must say so; the fit answers well.  No |error| > 4 sigma in either."""
    s = double_study(n=50, seed=5, modes=(mode,), position1_time_s=120.0, position2_time_s=700.0)[mode]
    e, sig = np.abs(s.error[-1]), s.sigma[-1]
    assert np.all(e <= 4 * sig)
    if mode == 'fit':
        assert np.percentile(e, 95) <= 0.1 * DEG


@pytest.mark.parametrize('free', [False, True], ids=['held', 'free'])
def test_compiled_fit_step_equals_the_numpy_path(free):
    """``PositionFit.update``'s compiled step (predict through the turn + update, one loop over
    the runs) and ``SwingTracker.update``'s give the numpy path's numbers bit for bit, gaps (the
    turn's doubt) included."""
    from gyrocompass_ros.core import compiled
    rng = np.random.default_rng(8)
    runs = [PlatformParams(vehicle_heading_deg=h, seed=i, azimuth_free=free)
            for i, h in enumerate((10.0, 100.0, 200.0))]
    phases = rng.uniform(0, 2 * np.pi, 3)
    drop = set(np.flatnonzero(rng.random(1801) < 0.2))
    p = AlignmentParams(method='double', azimuth_free=free)
    assert compiled.enabled()                            # numba is pinned
    out = []
    for on in (True, False):
        with compiled.switched(on):
            est, err = _run(p, runs, phases, lambda t: round(t / 0.5) not in drop)
        out.append((err, est.azimuth_sigma, est.drift, est.fit2.x, est.fit2.P, est.swing.theta,
                    est.swing.unseen_var))
    for a, b in zip(*out):
        assert np.array_equal(a, b)
