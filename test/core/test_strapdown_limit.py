"""The strapdown covariance limit against the closed forms of DESIGN.md §8."""
import numpy as np
import pytest

from gyrocompass_ros.core.strapdown.limit import heading_sigma, sigma_at
from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams
from gyrocompass_ros.core.units import DEG, DEG_PER_H, EARTH_RATE

QUIET = dict(gyro_bias_instability_deg_h=0.0, gyro_scale_factor_ppm=0.0, gyro_misalignment_urad=0.0,
             accel_vrw_m_s_rt_h=1e-4, zero_velocity_sigma_m_s=1e-6)
UN = EARTH_RATE * np.cos(45.0 * DEG)


def test_one_position_is_held_at_the_east_bias():
    """sigma -> sigma(e_E) / (Omega cos lat): 0.027 deg for 0.005 deg/h at 45 deg (DESIGN §8)."""
    ap = StrapdownAlignmentParams(gyro_bias_deg_h=0.005, gyro_arw_deg_rt_h=1e-5, **QUIET)
    t, s = heading_sigma(ap, (), duration_s=900.0)
    floor = 0.005 * DEG_PER_H / UN
    assert floor / DEG == pytest.approx(0.0269, abs=1e-4)
    assert sigma_at(t, s, 900.0) == pytest.approx(floor, rel=0.01)
    assert np.all(s[1:] <= s[:-1] + 1e-15) and np.all(s >= floor * (1 - 1e-9))


@pytest.mark.parametrize('arw', [0.002, 0.1])
def test_white_gyro_noise_sets_the_floor_n_over_omega_cos_lat_sqrt_t(arw):
    """Bias known: sigma = N / (Omega cos lat sqrt(T)) (0.037 deg at 5 min, 0.022 at 15 for the FOG)."""
    ap = StrapdownAlignmentParams(gyro_bias_deg_h=1e-6, gyro_arw_deg_rt_h=arw, **QUIET)
    t, s = heading_sigma(ap, (), duration_s=900.0)
    N = arw * DEG / 60
    for T in (300.0, 900.0):
        assert sigma_at(t, s, T) == pytest.approx(N / (UN * np.sqrt(T)), rel=0.01)


def test_a_half_turn_at_mid_time_separates_the_bias_down_to_the_noise_floor():
    """An unknown bias of 0.02 deg/h holds one position at ~0.11 deg; a half turn at the middle of T
    brings the heading to the white-noise form over the two positions (each half estimates heading
    plus or minus the east bias; their mean is the heading), within 1%.  (A larger bias breaks the
    form: its vertical component turns the heading by e_D T, which no turn about the vertical
    reveals -- 0.25 deg in 15 min at 1 deg/h.)"""
    ap = StrapdownAlignmentParams(gyro_bias_deg_h=0.02, gyro_arw_deg_rt_h=0.002, **QUIET)
    t1, s1 = heading_sigma(ap, (), duration_s=900.0)
    turn = 2 * 180.0 / 20.0
    t2, s2 = heading_sigma(ap, (450.0 - turn / 2,), duration_s=900.0)
    N = 0.002 * DEG / 60
    assert sigma_at(t2, s2, 900.0) == pytest.approx(N / (UN * np.sqrt(900.0 - turn)), rel=0.01)
    assert sigma_at(t1, s1, 900.0) > 4 * sigma_at(t2, s2, 900.0)


def test_the_navigation_grade_limit_the_targets_speak_of():
    ap = StrapdownAlignmentParams()
    t, s = heading_sigma(ap, (60.0,), duration_s=900.0)
    assert 0.035 < sigma_at(t, s, 300.0) / DEG < 0.05 and 0.025 < sigma_at(t, s, 900.0) / DEG < 0.035
