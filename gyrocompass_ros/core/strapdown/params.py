"""The strapdown schemas: the parked IMU and its scenario (:class:`StrapdownParams`) and
the alignment that finds north with it (:class:`StrapdownAlignmentParams`).

The same machinery as the platform's (:mod:`gyrocompass_ros.core.schema`): names with
their units, ranges with both bounds.  The sensor grade (gyro and accelerometer errors),
the site and the mounting carry the same names in both, so one params file
(``config/strapdown_*.yaml``, under ``/**``) describes the IMU once to the model and to
the estimators.  The defaults are the navigation grade (FOG) at 45 deg with one 180 deg
rotation at 60 s (``config/strapdown_navigation.yaml``).

Frames: NED local level (n); the vehicle (v) x forward, y right, z down; the IMU's
sensor frame (b) is the vehicle's rotated by the mounting (roll, pitch, yaw, ZYX).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..schema import ParameterError, Schema, param
from ..units import DEG, DEG_PER_H
from .rotations import euler_to_dcm

UG = 9.80665e-6                        # m/s^2 per micro-g
RT_H = 60.0                            # sqrt(s) per sqrt(h)
OUTPUTS = ('rate', 'increment')
STRAPDOWN_METHODS = ('strapdown_coarse', 'strapdown_kalman')


# --- fields both schemas have (factories: a field object cannot be shared) ---------------
def _latitude():
    return param(45.0, 'deg', 'geodetic latitude of the parked IMU (WGS84); north finding needs |lat| < 89',
                 min=-89.0, max=89.0, min_open=True, max_open=True)


def _height():
    return param(0.0, 'm', 'height above the WGS84 ellipsoid', min=-1000.0, max=10000.0)


def _mount(axis):
    return param(0.0, 'deg', f'mounting {axis} of the IMU relative to the vehicle (ZYX, vehicle to IMU)',
                 min=-180.0, max=180.0)


def _gyro_bias():
    return param(0.005, 'deg/h', 'gyro turn-on bias, std per axis (each run draws its own)', min=0.0,
                 max=1000.0)


def _gyro_arw():
    return param(0.002, 'deg/sqrt(h)', 'gyro angle random walk N', min=0.0, max=10.0)


def _gyro_bi():
    return param(0.001, 'deg/h', 'gyro bias instability: std of a first-order Gauss-Markov bias per axis',
                 min=0.0, max=1000.0)


def _gyro_tau():
    return param(300.0, 's', 'correlation time of the Gauss-Markov gyro bias', min=10.0, max=1e6)


def _gyro_sf():
    return param(5.0, 'ppm', 'gyro scale-factor error, std per axis', min=0.0, max=1e4)


def _gyro_mis():
    return param(5.0, 'urad', 'gyro axis misalignment, std per off-diagonal element', min=0.0, max=1e4)


def _accel_bias():
    return param(25.0, 'ug', 'accelerometer bias, std per axis (each run draws its own)', min=0.0, max=1e5)


def _accel_vrw():
    return param(0.003, 'm/s/sqrt(h)', 'accelerometer velocity random walk', min=0.0, max=10.0)


def _rate():
    return param(100.0, 'Hz', 'IMU sample rate', min=100.0, max=1000.0)


@dataclass(frozen=True)
class StrapdownParams(Schema):
    """A strapdown IMU on a parked vehicle (DESIGN.md §8), batched over runs by the model.

    The vehicle sways in roll, pitch and yaw (a sine per axis) plus gusts (per axis, three
    sines of random frequency up to ``gust_max_hz`` and random phase, ``gust_sigma_deg``
    RMS); the IMU sits at the centre of the sway (no lever arm: its velocity is zero).
    ``rotation_count`` rotations about the vertical (a turntable, or the vehicle turning
    on the spot) of ``rotation_angle_deg`` each, the first at ``rotation_time_s``, each
    later one ``rotation_period_s`` after the one before, with the smooth profile
    ``angle (s - sin(2 pi s) / (2 pi))`` (rate peak ``rotation_rate_deg_s`` at mid-turn).
    """
    latitude_deg: float = _latitude()
    height_m: float = _height()
    vehicle_heading_deg: float = param(30.0, 'deg', 'mean vehicle heading, clockwise from true north',
                                       min=-360.0, max=360.0)
    vehicle_roll_deg: float = param(0.5, 'deg', 'mean vehicle roll', min=-30.0, max=30.0)
    vehicle_pitch_deg: float = param(-1.0, 'deg', 'mean vehicle pitch', min=-30.0, max=30.0)
    sway_roll_deg: float = param(0.05, 'deg', 'roll sway amplitude', min=0.0, max=10.0)
    sway_pitch_deg: float = param(0.05, 'deg', 'pitch sway amplitude', min=0.0, max=10.0)
    sway_yaw_deg: float = param(0.02, 'deg', 'yaw sway amplitude', min=0.0, max=10.0)
    sway_roll_period_s: float = param(4.0, 's', 'roll sway period', min=0.5, max=600.0)
    sway_pitch_period_s: float = param(5.0, 's', 'pitch sway period', min=0.5, max=600.0)
    sway_yaw_period_s: float = param(7.0, 's', 'yaw sway period', min=0.5, max=600.0)
    gust_sigma_deg: float = param(0.01, 'deg', 'RMS angle of the gusts, each axis', min=0.0, max=5.0)
    gust_max_hz: float = param(2.0, 'Hz', 'highest gust frequency (frequencies uniform from a tenth of it)',
                               min=0.01, max=10.0)
    mount_roll_deg: float = _mount('roll')
    mount_pitch_deg: float = _mount('pitch')
    mount_yaw_deg: float = _mount('yaw')
    rotation_count: int = param(1, '1', 'rotations about the vertical (0: one position)', min=0, max=100)
    rotation_time_s: float = param(60.0, 's', 'start of the first rotation', min=0.0, max=86400.0)
    rotation_period_s: float = param(180.0, 's', "from one rotation's start to the next's", min=1.0,
                                     max=86400.0)
    rotation_angle_deg: float = param(180.0, 'deg', 'angle of each rotation (signed; clockwise > 0)',
                                      min=-720.0, max=720.0)
    rotation_alternate: bool = param(True, '', 'every other rotation turns back (+angle, -angle, ...)')
    rotation_rate_deg_s: float = param(20.0, 'deg/s', 'peak rate of a rotation', min=0.1, max=500.0)
    gyro_bias_deg_h: float = _gyro_bias()
    gyro_arw_deg_rt_h: float = _gyro_arw()
    gyro_bias_instability_deg_h: float = _gyro_bi()
    gyro_bias_tau_s: float = _gyro_tau()
    gyro_scale_factor_ppm: float = _gyro_sf()
    gyro_misalignment_urad: float = _gyro_mis()
    accel_bias_ug: float = _accel_bias()
    accel_vrw_m_s_rt_h: float = _accel_vrw()
    sample_rate_hz: float = _rate()
    imu_output: str = param('rate', '', "what the IMU outputs: 'rate' (rad/s, m/s^2: sensor_msgs/Imu) or "
                            "'increment' (rad, m/s over each sample interval)", choices=OUTPUTS)
    seed: int = param(1, '1', "seed of the run's draws and noise", min=0, max=2**32 - 1)

    @property
    def rotation_duration_s(self) -> float:
        """How long one rotation lasts: twice the mean rate is the peak."""
        return 2.0 * abs(self.rotation_angle_deg) / self.rotation_rate_deg_s

    def check(self) -> None:
        if self.rotation_count > 1 and self.rotation_period_s <= self.rotation_duration_s:
            raise ParameterError('rotation_period_s', self.rotation_period_s,
                                 f'a rotation lasts {self.rotation_duration_s:g} s: the next must start '
                                 'later')


@dataclass(frozen=True)
class StrapdownAlignmentParams(Schema):
    """North finding with a parked strapdown IMU: coarse (inertial frame) and fine (Kalman).

    The sensor grade, site and mounting under the model's names (what the estimator
    knows of the IMU); the rotations are found from the gyros, not scheduled.
    """
    method: str = param('strapdown_kalman', '', 'alignment method', choices=STRAPDOWN_METHODS,
                        read_only=True)
    latitude_deg: float = _latitude()
    height_m: float = _height()
    mount_roll_deg: float = _mount('roll')
    mount_pitch_deg: float = _mount('pitch')
    mount_yaw_deg: float = _mount('yaw')
    gyro_bias_deg_h: float = _gyro_bias()
    gyro_arw_deg_rt_h: float = _gyro_arw()
    gyro_bias_instability_deg_h: float = _gyro_bi()
    gyro_bias_tau_s: float = _gyro_tau()
    gyro_scale_factor_ppm: float = _gyro_sf()
    gyro_misalignment_urad: float = _gyro_mis()
    accel_bias_ug: float = _accel_bias()
    accel_vrw_m_s_rt_h: float = _accel_vrw()
    sample_rate_hz: float = _rate()
    coarse_time_s: float = param(60.0, 's', 'coarse alignment window (ends earlier at the first rotation)',
                                 min=5.0, max=3600.0)
    filter_step_s: float = param(1.0, 's', 'Kalman step: the IMU samples between two steps are accumulated '
                                 'with coning and sculling corrections', min=0.01, max=2.0)
    zero_velocity_sigma_m_s: float = param(1e-4, 'm/s', 'std of the zero-velocity measurement (parked '
                                           'vehicle: what its motion and the discretisation leave)',
                                           min=1e-7, max=1.0)
    rotation_detect_deg_s: float = param(3.0, 'deg/s', 'a mean rate about the vertical above this is a '
                                         'rotation (scale-factor and misalignment noise apply)',
                                         min=0.1, max=100.0)
    innovation_gate: float = param(5.0, '1', 'Kalman: a measurement whose innovation exceeds this many '
                                   'of its sigmas is rejected', min=2.0, max=100.0)
    monitor_window_s: float = param(30.0, 's', 'sliding window of the innovation consistency monitor',
                                    min=2.0, max=3600.0)
    monitor_restart_s: float = param(60.0, 's', 'an inconsistency that lasts this long restarts',
                                     min=1.0, max=3600.0)
    max_gap_s: float = param(1.0, 's', 'a gap between IMU samples longer than this restarts the alignment',
                             min=0.001, max=3600.0)
    aligned_sigma_deg: float = param(0.1, 'deg', 'aligned once the heading sigma is below', min=0.0,
                                     min_open=True, max=180.0)
    duration_s: float = param(900.0, 's', 'alignment deadline: not aligned by then is a failure',
                              min=0.0, min_open=True, max=864000.0)

    def check(self) -> None:
        if self.filter_step_s * self.sample_rate_hz < 1.0:
            raise ParameterError('filter_step_s', self.filter_step_s, 'must hold at least one IMU sample')


def sensor_si(p) -> dict:
    """The grade of ``p`` (either schema) in SI: rad/s, rad/sqrt(s), m/s^2, m/s/sqrt(s), 1."""
    return dict(gyro_bias=p.gyro_bias_deg_h * DEG_PER_H, arw=p.gyro_arw_deg_rt_h * DEG / RT_H,
                gm_sigma=p.gyro_bias_instability_deg_h * DEG_PER_H, gm_tau=p.gyro_bias_tau_s,
                scale_factor=p.gyro_scale_factor_ppm * 1e-6, misalignment=p.gyro_misalignment_urad * 1e-6,
                accel_bias=p.accel_bias_ug * UG, vrw=p.accel_vrw_m_s_rt_h / RT_H)


def mount_matrix(p) -> np.ndarray:
    """``C_vb``: IMU axes in vehicle axes, from the mounting angles (ZYX)."""
    return euler_to_dcm(p.mount_roll_deg * DEG, p.mount_pitch_deg * DEG, p.mount_yaw_deg * DEG)

