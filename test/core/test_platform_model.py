"""Closed-form checks of the platform model (paper eq. 1); no ROS."""
import numpy as np
import pytest

from gyrocompass_ros.core.angles import wrap_pi
from gyrocompass_ros.core.params import PlatformParams
from gyrocompass_ros.core.platform import PlatformModel, correction_rate, turn_steps
from gyrocompass_ros.core.schema import ParameterError
from gyrocompass_ros.core.units import DEG, DEG_PER_H, EARTH_RADIUS, EARTH_RATE, GRAVITY

QUIET = dict(random_drift_sigma_deg_h=0.0, tilt_noise_rad=0.0, velocity_noise_m_s=0.0,
             gimbal_noise_arcmin=0.0, swing_amplitude_deg=0.0, accel_bias_g=0.0)


def run(model, seconds, every=1):
    out = []
    for k in range(int(round(seconds / model.h)) + 1):
        if k % every == 0:
            out.append(model.sample())
        model.step()
    return out


def test_steady_state_velocity_is_earth_rate_minus_drift():
    """V_x -> R(u_eta - e_y), V_y -> R(e_x - u_xi) once the levelling loop settles."""
    p = PlatformParams(**QUIET, drift_z_deg_h=0.0)
    m = PlatformModel(p)
    s = run(m, 2400, every=4800)[-1]
    chi = s.platform_azimuth[0]
    u_n = EARTH_RATE * np.cos(p.latitude_rad)
    ex, ey, _ = p.drift_rad_s
    expect = EARTH_RADIUS * np.array([u_n * np.cos(chi) - ey, ex + u_n * np.sin(chi)])
    assert np.allclose(s.true_velocity[0], expect, rtol=0, atol=0.02)


def test_levelling_loop_frequency_and_damping_match_gains():
    """Fit the tilt transient: omega_n^2 = k_u g / R, 2 zeta omega_n = k_n / R."""
    p = PlatformParams(**QUIET, drift_x_deg_h=0.0, drift_y_deg_h=0.0, drift_z_deg_h=0.0,
                       latitude_deg=0.0, initial_tilt_y_deg=0.0, k_n_m_s=5e4)
    m = PlatformModel(p)
    samples = run(m, 600)
    t = np.array([s.t for s in samples])
    ax = np.array([s.alpha[0, 0] for s in samples])
    # alpha_x'' = -(k_u g / R) alpha_x - (k_n / R) alpha_x' (plus Earth-rate forcing, tiny);
    # least squares on finite differences
    h = m.h
    acc = (ax[2:] - 2 * ax[1:-1] + ax[:-2]) / h ** 2
    vel = (ax[2:] - ax[:-2]) / (2 * h)
    A = np.stack([ax[1:-1], vel, np.ones_like(vel)], axis=1)
    (c0, c1, _), *_ = np.linalg.lstsq(A, acc, rcond=None)
    wn2, two_zeta_wn = -c0, -c1
    assert wn2 == pytest.approx(p.k_u * GRAVITY / EARTH_RADIUS, rel=0.01)
    assert two_zeta_wn == pytest.approx(p.k_n_m_s / EARTH_RADIUS, rel=0.01)
    assert t[-1] == pytest.approx(600.0)


def test_single_gyrocompass_error_is_the_east_drift_closed_form():
    """atan2(Vy, Vx) with 3 deg/h drifts is off by atan2 of the drift-perturbed Earth rate
    (~35 deg, paper)."""
    p = PlatformParams(**QUIET, drift_z_deg_h=0.0)
    m = PlatformModel(p)
    s = run(m, 2400, every=4800)[-1]
    chi = s.platform_azimuth[0]
    est = np.arctan2(s.true_velocity[0, 1], s.true_velocity[0, 0])
    u_n = EARTH_RATE * np.cos(p.latitude_rad)
    ex, ey, _ = p.drift_rad_s
    closed = np.arctan2(u_n * np.sin(chi) + ex, u_n * np.cos(chi) - ey)
    err = wrap_pi(est - chi) / DEG
    assert wrap_pi(est - closed) / DEG == pytest.approx(0.0, abs=0.01)
    assert 25.0 < abs(err) < 45.0        # the paper's ~35 deg


def test_vehicle_swing_is_smoothed_twentyfold():
    """1 deg / 8 s of vehicle swing leaves <= 0.05 deg of platform azimuth motion."""
    p = PlatformParams(random_drift_sigma_deg_h=0.0, drift_z_deg_h=0.0, gimbal_noise_arcmin=0.0)
    m = PlatformModel(p)
    samples = run(m, 400)[400:]
    chi = np.array([s.platform_azimuth[0] for s in samples])
    veh = np.array([s.vehicle_heading[0] for s in samples])
    swing_platform = (chi.max() - chi.min()) / 2 / DEG
    swing_vehicle = (veh.max() - veh.min()) / 2 / DEG
    assert swing_vehicle == pytest.approx(1.0, abs=0.01)
    assert swing_platform <= 0.05
    assert swing_vehicle / swing_platform >= 20.0


def test_peak_correction_rate_in_paper_case():
    """The levelling correction stays below the paper's 3e-4 1/s (1 deg/min)."""
    m = PlatformModel(PlatformParams())
    vss = m.steady_velocity()
    samples = run(m, 900)
    v = np.array([s.true_velocity[0] for s in samples])
    levelling = np.abs(correction_rate(v - vss)).max()
    total = np.abs(correction_rate(v)).max()
    assert levelling <= 3e-4
    assert total <= 3.3e-4           # including the Earth-rate part the loop must track


def test_gauss_markov_drift_variance_and_correlation_time():
    """Exact discretisation: stationary sigma and exp(-mu tau) autocorrelation (200 runs)."""
    sigma, mu = 0.01, 1e-2
    runs = [PlatformParams(**{**QUIET, 'random_drift_sigma_deg_h': sigma}, random_drift_mu_per_s=mu,
                           seed=i) for i in range(200)]
    m = PlatformModel(runs)
    samples = run(m, 1000, every=20)                          # every 10 s
    d = np.array([s.drift[:, 0] for s in samples]) - m.eps_bar[:, 0]   # (T, B)
    d /= DEG_PER_H
    assert np.std(d) == pytest.approx(sigma, rel=0.05)
    lag = 10                                                  # 100 s
    rho = np.mean(d[:-lag] * d[lag:]) / np.mean(d * d)
    assert rho == pytest.approx(np.exp(-mu * 100.0), abs=0.05)


def test_index_turns_platform_by_180_within_indexing_error():
    p = PlatformParams(**QUIET)
    m = PlatformModel(p)
    before = m.sample()
    assert m.command_index()[0]
    n = turn_steps(p.slew_rate_deg_s, p.step_s)
    assert not m.command_index()[0]            # refused while turning
    m.step(n)
    after = m.sample()
    turn = wrap_pi(after.platform_azimuth - before.platform_azimuth - np.pi)[0] / DEG * 60
    reading = wrap_pi(after.gimbal_angle - before.gimbal_angle - np.pi)[0] / DEG * 60
    assert abs(turn) <= p.indexing_error_arcmin + 0.1
    assert abs(reading) < 0.3                  # the sensor reads the nominal 180 deg (+ azimuth-loop motion)
    assert n * p.step_s == pytest.approx(180.0 / p.slew_rate_deg_s)


def test_batch_equals_single_runs():
    """Run i of a batch is bit-for-bit the single run with the same parameters."""
    runs = [PlatformParams(vehicle_heading_deg=h, seed=s) for h, s in ((0, 3), (135, 4), (250, 5))]
    batch = PlatformModel(runs)
    singles = [PlatformModel(r) for r in runs]
    for k in range(200):
        if k == 100:
            batch.command_index()
            for s in singles:
                s.command_index()
        b = batch.sample()
        for i, s in enumerate(singles):
            one = s.sample()
            np.testing.assert_array_equal(b.tilt[i], one.tilt[0])
            np.testing.assert_array_equal(b.velocity[i], one.velocity[0])
            np.testing.assert_array_equal(b.gimbal_angle[i], one.gimbal_angle[0])
            s.step()
        batch.step()


def test_reset_replays_identically():
    m = PlatformModel(PlatformParams())
    first = [m.sample().tilt.copy() for _ in range(1) for __ in [m.step()]]
    m.reset()
    again = [m.sample().tilt.copy() for _ in range(1) for __ in [m.step()]]
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize('changes, name', [
    (dict(latitude_deg=89.0), 'latitude_deg'), (dict(latitude_deg=-95.0), 'latitude_deg'),
    (dict(step_s=0.0), 'step_s'), (dict(k_u=-1.0), 'k_u'), (dict(k_n_m_s=0.0), 'k_n_m_s'),
    (dict(random_drift_sigma_deg_h=-0.1), 'random_drift_sigma_deg_h'),
    (dict(velocity_noise_m_s=float('nan')), 'velocity_noise_m_s'),
])
def test_bad_parameters_are_refused_by_name(changes, name):
    with pytest.raises(ParameterError) as err:
        PlatformParams(**changes)
    assert err.value.name == name and name in str(err.value)


def test_parameter_types_are_checked_and_yaml_numbers_read():
    assert PlatformParams(k_n_m_s='2e5').k_n_m_s == 2e5          # YAML 1.1 reads 2e5 as a string
    assert isinstance(PlatformParams(latitude_deg=45).latitude_deg, float)
    for bad in (dict(latitude_deg='north'), dict(seed=1.5), dict(step_s=True), dict(k_u=None)):
        with pytest.raises(ParameterError) as err:
            PlatformParams(**bad)
        assert err.value.name in bad
