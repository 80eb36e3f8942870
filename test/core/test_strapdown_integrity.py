"""Integrity over the strapdown schema's ranges (DESIGN.md §7): no misleading heading.

Scenarios drawn with a fixed seed across what ``StrapdownParams`` admits -- latitude to
+-80 deg, grades from navigation to worse than tactical, sway and gusts, mounting, up to three
rotations at any rate, 100-400 Hz, rates or increments -- and each run: no published heading
off by more than 4 of its own sigmas, at any recorded time, for either method.
"""
import numpy as np
import pytest

from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from gyrocompass_ros.core.strapdown.procedure import run_strapdown

SHARED = ('latitude_deg', 'height_m', 'mount_roll_deg', 'mount_pitch_deg', 'mount_yaw_deg', 'gyro_bias_deg_h',
          'gyro_arw_deg_rt_h', 'gyro_bias_instability_deg_h', 'gyro_bias_tau_s', 'gyro_scale_factor_ppm',
          'gyro_misalignment_urad', 'accel_bias_ug', 'accel_vrw_m_s_rt_h', 'sample_rate_hz')


def scenario(rng) -> dict:
    grade = 10 ** rng.uniform(0.0, 2.5)              # 1 (navigation) .. 300x
    rate = float(rng.choice([20.0, 45.0, 90.0]))
    count = int(rng.integers(0, 4))
    return dict(
        latitude_deg=float(rng.uniform(-80, 80)), height_m=float(rng.uniform(-100, 3000)),
        vehicle_roll_deg=float(rng.uniform(-10, 10)), vehicle_pitch_deg=float(rng.uniform(-10, 10)),
        sway_roll_deg=float(rng.uniform(0, 1.0)), sway_pitch_deg=float(rng.uniform(0, 1.0)),
        sway_yaw_deg=float(rng.uniform(0, 0.3)), gust_sigma_deg=float(rng.uniform(0, 0.1)),
        mount_roll_deg=float(rng.uniform(-180, 180)), mount_pitch_deg=float(rng.uniform(-30, 30)),
        mount_yaw_deg=float(rng.uniform(-180, 180)),
        rotation_count=count, rotation_time_s=float(rng.uniform(20, 80)), rotation_rate_deg_s=rate,
        rotation_period_s=float(rng.uniform(30, 60)),
        rotation_angle_deg=float(rng.choice([90.0, 180.0, -180.0])),
        gyro_bias_deg_h=0.005 * grade, gyro_arw_deg_rt_h=0.002 * grade ** 0.75,
        gyro_bias_instability_deg_h=0.001 * grade, gyro_scale_factor_ppm=5.0 * grade,
        gyro_misalignment_urad=5.0 * grade, accel_bias_ug=25.0 * grade ** 0.7,
        accel_vrw_m_s_rt_h=0.003 * grade ** 0.5, sample_rate_hz=float(rng.choice([100.0, 200.0])),
        imu_output=str(rng.choice(['rate', 'increment'])))


@pytest.mark.parametrize('k', range(6))
def test_no_misleading_heading_across_the_schema(k):
    rng = np.random.default_rng(2200 + k)
    values = scenario(rng)
    base = StrapdownParams(**values)
    ap = StrapdownAlignmentParams(**{n: values[n] for n in SHARED if n in values})
    runs = [base.replace(vehicle_heading_deg=float(h), seed=1000 * k + i)
            for i, h in enumerate(rng.uniform(0, 360, 12))]
    traces, _ = run_strapdown(runs, ap, ('strapdown_coarse', 'strapdown_kalman'), 200.0)
    for tr in traces:
        ok = np.isfinite(tr.error)
        z = np.abs(tr.error[ok]) / tr.sigma[ok]
        assert z.size and np.max(z) <= 4.0, (tr.name, values, float(np.max(z)))
