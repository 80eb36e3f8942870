"""The parked strapdown IMU model: closed forms, the schema's ranges, batch independence, and
pyins' simulator (``pyins.sim.generate_imu``) reading for reading."""
import numpy as np
import pytest

from gyrocompass_ros.core.schema import ParameterError
from gyrocompass_ros.core.strapdown.earth import normal_gravity
from gyrocompass_ros.core.strapdown.model import StrapdownModel
from gyrocompass_ros.core.strapdown.params import StrapdownParams, sensor_si
from gyrocompass_ros.core.units import DEG, EARTH_RATE

QUIET = dict(sway_roll_deg=0.0, sway_pitch_deg=0.0, sway_yaw_deg=0.0, gust_sigma_deg=0.0)


def test_parked_level_imu_reads_earth_rate_and_gravity():
    p = StrapdownParams(latitude_deg=45.0, vehicle_heading_deg=0.0, vehicle_roll_deg=0.0,
                        vehicle_pitch_deg=0.0, rotation_count=0, **QUIET)
    blk = StrapdownModel([p], errors=False).block(10)
    lat = 45.0 * DEG
    np.testing.assert_allclose(blk.gyro[0], np.tile([EARTH_RATE * np.cos(lat), 0, -EARTH_RATE * np.sin(lat)],
                                                    (10, 1)), atol=1e-18)
    np.testing.assert_allclose(blk.accel[0], np.tile([0, 0, -normal_gravity(lat)], (10, 1)), atol=1e-14)
    assert normal_gravity(0.0) == pytest.approx(9.7803253359)
    assert normal_gravity(np.pi / 2) == pytest.approx(9.8321849378)


def test_rotation_turns_the_heading_by_its_angle_at_its_rate():
    p = StrapdownParams(rotation_time_s=1.0, rotation_rate_deg_s=30.0, rotation_angle_deg=180.0, **QUIET)
    m = StrapdownModel([p], errors=False)
    blk = m.block(int(20 * p.sample_rate_hz))
    y = np.unwrap(blk.truth_heading[0])
    assert y[-1] - y[0] == pytest.approx(np.pi, abs=1e-12)
    rate = np.diff(y) * p.sample_rate_hz
    assert np.max(rate) == pytest.approx(30.0 * DEG, rel=1e-3)
    # the gyros see it: the integrated vertical rate (less Earth rate) is the angle
    down = np.array([np.sin(-p.vehicle_pitch_deg * DEG), 0, 1.0])
    assert np.sum(blk.gyro[0] @ down) / p.sample_rate_hz == pytest.approx(np.pi, rel=2e-3)


def test_errors_have_their_statistics():
    p = StrapdownParams(gyro_bias_deg_h=1.0, gyro_arw_deg_rt_h=0.1, gyro_bias_instability_deg_h=0.0,
                        gyro_scale_factor_ppm=0.0, gyro_misalignment_urad=0.0, accel_bias_ug=100.0,
                        accel_vrw_m_s_rt_h=0.05, rotation_count=0, **QUIET)
    runs = [p.replace(seed=s) for s in range(400)]
    clean = StrapdownModel(runs, errors=False).block(200)
    m = StrapdownModel(runs)
    blk = m.block(200)
    s = sensor_si(p)
    dw = blk.gyro - clean.gyro
    assert np.std(m.bias) == pytest.approx(s['gyro_bias'], rel=0.1)
    white = dw - m.bias[:, None, :]
    assert np.std(white) == pytest.approx(s['arw'] * np.sqrt(p.sample_rate_hz), rel=0.02)
    df = blk.accel - clean.accel - m.accel_bias[:, None, :]
    assert np.std(df) == pytest.approx(s['vrw'] * np.sqrt(p.sample_rate_hz), rel=0.02)


def test_a_run_is_the_same_in_any_batch():
    runs = [StrapdownParams(seed=s, vehicle_heading_deg=10.0 * s) for s in range(5)]
    a = StrapdownModel(runs).block(150)
    b = StrapdownModel(runs[3:4]).block(150)
    assert np.array_equal(a.gyro[3], b.gyro[0]) and np.array_equal(a.accel[3], b.accel[0])


@pytest.mark.parametrize('name,value', [('latitude_deg', 89.0), ('sample_rate_hz', 50.0),
                                        ('gyro_bias_tau_s', 1.0), ('imu_output', 'delta'),
                                        ('rotation_rate_deg_s', 0.0)])
def test_schema_refuses_values_outside_its_ranges(name, value):
    with pytest.raises(ParameterError, match=name):
        StrapdownParams(**{name: value})


def test_rotations_must_not_overlap():
    with pytest.raises(ParameterError, match='rotation_period_s'):
        StrapdownParams(rotation_count=2, rotation_period_s=10.0, rotation_rate_deg_s=20.0)


# ---------------------------------------------------------------- pyins, reading for reading
def _pyins(p, n):
    pyins_sim = pytest.importorskip('pyins.sim')
    import pyins.earth
    m = StrapdownModel([p], earth_rate=pyins.earth.RATE, errors=False)
    blk = m.block(n)
    rph = np.column_stack([np.full(n, p.vehicle_roll_deg), np.full(n, p.vehicle_pitch_deg),
                           np.degrees(np.unwrap(blk.truth_heading[0]))])
    _, imu = pyins_sim.generate_imu(blk.t, np.tile([p.latitude_deg, 10.0, p.height_m], (n, 1)), rph,
                                    np.zeros((n, 3)), p.imu_output)
    return blk, imu.values


@pytest.mark.parametrize('rate_hz', [100.0, 1000.0])
def test_pyins_increments_equal_ours_through_a_rotation(rate_hz):
    """Increments: gyros to 1e-8 of the largest reading, rest and rotation alike; the specific force
    to 1e-8 of ``g h`` at rest.  While rotating, pyins' accelerometer increments (a truncated series
    on its rotation spline's coefficients) differ from ours by up to 3e-10 m/s whatever the rate
    (3e-9 of ``g h`` at 100 Hz, 3e-8 at 1000 Hz); ours are exact (the next test): bounded at 5e-10."""
    p = StrapdownParams(latitude_deg=45.0, height_m=100.0, vehicle_roll_deg=1.0, vehicle_pitch_deg=-2.0,
                        rotation_time_s=2.0, rotation_rate_deg_s=20.0, sample_rate_hz=rate_hz,
                        imu_output='increment', **QUIET)
    n = int(24 * rate_hz)
    blk, theirs = _pyins(p, n)
    h = 1.0 / rate_hz
    dw = np.abs(blk.gyro[0, 1:] - theirs[1:, :3])      # pyins repeats its first increment
    df = np.abs(blk.accel[0, 1:] - theirs[1:, 3:])
    assert dw.max() <= 1e-8 * np.abs(theirs[1:, :3]).max()
    rest = (blk.t[1:] < 2.0) | (blk.t[1:] > 2.0 + p.rotation_duration_s)
    assert df[rest].max() <= 1e-8 * normal_gravity(45.0 * DEG, 100.0) * h
    assert df.max() <= 5e-10


def test_our_increments_are_the_integral_of_our_rates():
    """The model's 3-point rule on the exact rates against an 8-point one, mid-rotation, in gusts."""
    from gyrocompass_ros.core.strapdown.model import _truth
    p = StrapdownParams(rotation_time_s=0.0, rotation_rate_deg_s=100.0, sample_rate_hz=100.0,
                        imu_output='increment', sway_roll_deg=2.0, gust_sigma_deg=0.5)
    m = StrapdownModel([p], errors=False)
    blk = m.block(200)
    h, k = m.h, 150
    xs, ws = np.polynomial.legendre.leggauss(8)
    w, f, iw, if_ = np.empty(3), np.empty(3), np.zeros(3), np.zeros(3)
    for x, wt in zip(xs, ws):
        _truth(blk.t[k] - h / 2 + x * h / 2, m.prm[0], w, f)
        iw += wt * h / 2 * w
        if_ += wt * h / 2 * f
    np.testing.assert_allclose(blk.gyro[0, k], iw, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(blk.accel[0, k], if_, rtol=1e-12, atol=1e-16)


def test_pyins_rates_equal_ours_and_its_specific_force_is_its_spline_rounding():
    """Rates: the gyros to 1e-8 relative; pyins' specific force is the second derivative of a
    spline through ECEF positions of 6.4e6 m, whose rounding is ``~4 eps |r| / h^2`` (6e-5 m/s^2 at
    100 Hz, 6e-3 at 1000): every difference is within 8 eps |r| / h^2 of ours, and ours is exact
    (the increments above agree to 1e-8)."""
    p = StrapdownParams(latitude_deg=45.0, height_m=100.0, vehicle_roll_deg=1.0, vehicle_pitch_deg=-2.0,
                        rotation_time_s=2.0, rotation_rate_deg_s=20.0, sample_rate_hz=100.0, **QUIET)
    blk, theirs = _pyins(p, 2400)
    assert np.abs(blk.gyro[0] - theirs[:, :3]).max() <= 1e-8 * np.abs(theirs[:, :3]).max()
    bound = 8 * np.finfo(float).eps * 6.4e6 / 0.01 ** 2
    assert np.abs(blk.accel[0] - theirs[:, 3:]).max() <= bound


def test_earth_rate_differs_from_pyins_by_the_named_constant():
    import math
    pyins_earth = pytest.importorskip('pyins.earth')
    assert abs(EARTH_RATE - pyins_earth.RATE) / EARTH_RATE < 1.5e-8
    assert math.isclose(pyins_earth.gravity(45.0, 100.0), normal_gravity(45.0 * DEG, 100.0), rel_tol=1e-15)


@pytest.mark.parametrize('grade', ['navigation', 'tactical', 'mems'])
def test_grade_files_name_only_schema_fields_and_are_valid(grade):
    from pathlib import Path

    from gyrocompass_ros.core.schema import load_yaml
    from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams
    values = load_yaml(Path(__file__).resolve().parents[2] / 'config' / f'strapdown_{grade}.yaml')
    from gyrocompass_ros.core.strapdown.session import ImuInputParams
    known = (set(StrapdownParams.field_map()) | set(StrapdownAlignmentParams.field_map())
             | set(ImuInputParams.field_map()))
    assert set(values) <= known, set(values) - known
    StrapdownParams.from_mapping(values, unknown='ignore')
    StrapdownAlignmentParams.from_mapping(values, unknown='ignore')
    assert ImuInputParams.from_mapping(values, unknown='ignore').input == 'imu'
