"""The paper's Kalman variant, in the world of its own A and in the physical one."""
import numpy as np

from gyrocompass_ros.core.angles import wrap_pi
from gyrocompass_ros.core.estimators import KalmanEstimator, PaperModel
from gyrocompass_ros.core.kalman_model import LinearWorld
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import feed
from gyrocompass_ros.core.units import DEG, DEG_PER_H

HEADINGS = np.array([0.0, 30.0, 135.0, 250.0]) * DEG
DRIFT = np.array([3.0, -3.0]) * DEG_PER_H       # the paper's Kalman case: ebar_y = -ebar_x
PAPER = AlignmentParams(kalman_variant='paper', step_s=1.0)


def averaged_heading(u_history):
    """Heading from the Earth-rate estimates averaged over the last 5 min (the paper averages)."""
    u = np.mean(u_history[-300:], axis=0)            # (B, 2)
    return np.arctan2(-u[:, 0], u[:, 1])


def test_paper_variant_in_its_own_world_converges_in_about_ten_minutes():
    world = LinearWorld(PAPER, 'paper', HEADINGS, DRIFT, tilt_rad=(2 * DEG, 2 * DEG), seed=3)
    est = KalmanEstimator(PAPER, len(HEADINGS), PaperModel)
    zeros = np.zeros(len(HEADINGS))
    history = []
    for k in range(601):
        tilt, vel = world.reading()
        est.update(world.t, tilt, vel, zeros, zeros)
        history.append(est.x[:, 4:6].copy())
        world.step()
    err = np.abs(wrap_pi(averaged_heading(history) - HEADINGS)) / DEG
    assert np.all(err <= 0.3)                                  # the paper: ~10 min, <= 0.3 deg
    assert np.allclose(est.drift, DRIFT, atol=0.3 * DEG_PER_H)
    # Q = I: the instantaneous heading is dominated by the tilt noise, its sigma meaningless
    assert np.all(est.azimuth_sigma > 1.0)


def test_paper_variant_in_the_physical_world_cannot_separate_drift_from_heading():
    runs = [PlatformParams(vehicle_heading_deg=h / DEG, drift_y_deg_h=-3.0, step_s=1.0) for h in HEADINGS]
    model = PlatformModel(runs)
    est = KalmanEstimator(PAPER, len(runs), PaperModel)
    history = []
    for _ in range(601):
        s = model.sample()
        feed(est, s)
        history.append(est.x[:, 4:6].copy())
        model.step()
    err = np.abs(wrap_pi(averaged_heading(history) - s.platform_azimuth)) / DEG
    assert np.all(err > 5.0)        # off by the east drift (~ e / (u cos lat) ~ 20 deg)
