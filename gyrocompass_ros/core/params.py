"""The parameter schemas of the platform, of the alignment and of the alignment node's own
options (:class:`AlignmentNodeParams`: what :class:`~gyrocompass_ros.core.session.AlignmentSession`
reads, and the node's frames, QoS and reporting; the other nodes' options are in
``nodes/options.py``).

The machinery (:func:`~gyrocompass_ros.core.schema.param`,
:class:`~gyrocompass_ros.core.schema.Schema`, YAML loading) is in
:mod:`gyrocompass_ros.core.schema`, the units in :mod:`gyrocompass_ros.core.units`.

Angles are in degrees and drifts in deg/h where that is what people write; the names
say so (``latitude_deg``, ``drift_x_deg_h``).  Everything on the wire and inside the
models is SI; the ``*_rad``/``*_rad_s`` properties convert.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..contract import PLATFORM_FRAME, QOS_DEPTH, VEHICLE_FRAME
from .schema import ParameterError, Schema, param
from .units import DEG, DEG_PER_H


# Fields that both the platform and the estimators know (the platform's design data).
# Factories, because a dataclass field object cannot be shared by two classes.
def _latitude():
    return param(60.0, 'deg', 'geodetic latitude; gyrocompassing needs |lat| < 89',
                 min=-89.0, max=89.0, min_open=True, max_open=True)


def _k_u():
    return param(250.0, '1', 'integral gain of the levelling loop', min=0.0, min_open=True, max=1e4)


def _k_n():
    return param(2e5, 'm/s', 'positional gain of the levelling loop', min=0.0, min_open=True, max=1e8)


def _gm_sigma():
    return param(0.01, 'deg/h', 'std of the Gauss-Markov random drift (each axis)', min=0.0, max=100.0)


def _gm_mu():
    return param(1e-2, '1/s', 'inverse correlation time mu of the random drift', min=1e-6, min_open=True,
                 max=10.0)


def _indexing_error():
    return param(3.5, 'arcmin', 'bound of the angle-sensor+servo error of a 180 deg turn '
                 '(each turn draws uniformly within +-bound)', min=0.0, max=60.0)


def _azimuth_tau():
    return param(30.0, 's', 'time constant of the azimuth loop holding the platform to the vehicle by the '
                 'angle sensor; vehicle swing reaches the platform through it (30 s smooths 1 deg/8 s ~24x); '
                 'unused with azimuth_free', min=1.0, max=3600.0)


def _azimuth_free():
    return param(False, '', 'free azimuth: no loop holds the platform to the vehicle, so it sees none of '
                 'the vehicle swing and its azimuth drifts at drift_z_deg_h')


def _tilt_noise():
    return param(1e-6, 'rad', 'white noise std of the accelerometer angle readings', min=0.0, max=0.1)


def _velocity_noise():
    return param(0.1, 'm/s', 'white noise std of the integrator outputs', min=0.0, max=100.0)


def _gimbal_noise():
    return param(0.1, 'arcmin', 'white noise std of the gimbal angle reading', min=0.0, max=600.0)


def _slew_rate():
    return param(10.0, 'deg/s', 'gimbal slew rate of the 180 deg turn', min=0.01, min_open=True, max=360.0)


def _step():
    return param(0.5, 's', 'integration (and sample) step h', min=1e-3, min_open=True, max=10.0,
                 read_only=True)


@dataclass(frozen=True)
class PlatformParams(Schema):
    """The platform, its error sources and the scenario (DESIGN.md §1, paper eq. 1).

    The defaults are the paper's headline case (``config/paper.yaml``).  In the
    simulator node every field but ``step_s`` and ``seed`` may be set while it runs;
    a new value is validated at once and takes effect at the next ``sim/reset``.
    """
    latitude_deg: float = _latitude()
    vehicle_heading_deg: float = param(30.0, 'deg', 'mean vehicle course, clockwise from true north',
                                       min=-360.0, max=360.0)
    initial_tilt_x_deg: float = param(2.0, 'deg', 'initial platform tilt alpha_x', min=-10.0, max=10.0)
    initial_tilt_y_deg: float = param(2.0, 'deg', 'initial platform tilt alpha_y', min=-10.0, max=10.0)
    initial_azimuth_error_deg: float = param(0.0, 'deg', 'initial platform azimuth error alpha_z',
                                             min=-10.0, max=10.0)
    drift_x_deg_h: float = param(3.0, 'deg/h', 'systematic drift of the x gyro', min=-100.0, max=100.0)
    drift_y_deg_h: float = param(3.0, 'deg/h', 'systematic drift of the y gyro', min=-100.0, max=100.0)
    drift_z_deg_h: float = param(0.3, 'deg/h', 'uncompensated systematic drift of the azimuth gyro',
                                 min=-100.0, max=100.0)
    random_drift_sigma_deg_h: float = _gm_sigma()
    random_drift_mu_per_s: float = _gm_mu()
    accel_bias_g: float = param(1e-5, 'g', 'accelerometer bias epsilon_a', min=-1e-2, max=1e-2)
    k_u: float = _k_u()
    k_n_m_s: float = _k_n()
    tilt_noise_rad: float = _tilt_noise()
    velocity_noise_m_s: float = _velocity_noise()
    swing_amplitude_deg: float = param(1.0, 'deg', 'amplitude of the vehicle azimuth swing', min=0.0,
                                       max=45.0)
    swing_period_s: float = param(8.0, 's', 'period of the vehicle azimuth swing', min=0.1,
                                  min_open=True, max=3600.0)
    swing_phase_deg: float = param(0.0, 'deg', 'phase of the vehicle azimuth swing at t = 0 '
                                   '(the swing is A sin(2 pi t / T + phase))', min=-360.0, max=360.0)
    heading_change_deg: float = param(0.0, 'deg', 'a scripted change of the vehicle heading (0: none; '
                                      'the vehicle is not parked then)', min=-360.0, max=360.0)
    heading_change_time_s: float = param(300.0, 's', 'when the scripted heading change begins',
                                         min=0.0, max=864000.0)
    heading_change_rate_deg_s: float = param(5.0, 'deg/s', 'the rate of the scripted heading change',
                                             min=0.0, min_open=True, max=360.0)
    azimuth_stabilisation_tau_s: float = _azimuth_tau()
    azimuth_free: bool = _azimuth_free()
    indexing_error_arcmin: float = _indexing_error()
    gimbal_noise_arcmin: float = _gimbal_noise()
    slew_rate_deg_s: float = _slew_rate()
    step_s: float = _step()
    seed: int = param(1, '1', 'seed of the random error sources', min=0, max=2**32 - 1, read_only=True)

    # --- SI views used by the model -------------------------------------------------
    @property
    def latitude_rad(self) -> float:
        return self.latitude_deg * DEG

    @property
    def drift_rad_s(self) -> tuple[float, float, float]:
        return (self.drift_x_deg_h * DEG_PER_H, self.drift_y_deg_h * DEG_PER_H,
                self.drift_z_deg_h * DEG_PER_H)


METHODS = ('double', 'kalman', 'kalman_two_position', 'single')
KALMAN_VARIANTS = ('consistent', 'paper')
DOUBLE_ESTIMATES = ('fit', 'window')


@dataclass(frozen=True)
class AlignmentParams(Schema):
    """The azimuth alignment: method, timing, and what the estimator knows of the platform.

    The platform design data (latitude, loop gains, random-drift model, slew rate,
    indexing error bound, step) carry the same names as in :class:`PlatformParams`, so
    one params file configures both nodes.
    """
    method: str = param('kalman_two_position', '', 'alignment method', choices=METHODS, read_only=True)
    kalman_variant: str = param('consistent', '', "single-position Kalman model: 'consistent' (default) "
                                "or 'paper' (the paper's A, F = I + A h, Q = I)", choices=KALMAN_VARIANTS,
                                read_only=True)
    latitude_deg: float = _latitude()
    k_u: float = _k_u()
    k_n_m_s: float = _k_n()
    random_drift_sigma_deg_h: float = _gm_sigma()
    random_drift_mu_per_s: float = _gm_mu()
    indexing_error_arcmin: float = _indexing_error()
    slew_rate_deg_s: float = _slew_rate()
    azimuth_stabilisation_tau_s: float = _azimuth_tau()
    azimuth_free: bool = _azimuth_free()
    step_s: float = _step()
    # the sensors, under the platform's names: one params file describes them once
    drift_z_deg_h: float = param(0.3, 'deg/h', 'uncompensated systematic drift of the azimuth gyro, as '
                                 'known (the two-position filter allows for at least its magnitude)',
                                 min=-100.0, max=100.0)
    tilt_noise_rad: float = _tilt_noise()
    velocity_noise_m_s: float = _velocity_noise()
    gimbal_noise_arcmin: float = _gimbal_noise()
    # double gyrocompassing schedule
    position1_time_s: float = param(540.0, 's', 'double: time in position 1 (settling + window)',
                                    min=0.0, min_open=True, max=86400.0)
    position2_time_s: float = param(340.0, 's', 'double: time in position 2 after the turn ends',
                                    min=0.0, min_open=True, max=86400.0)
    window_s: float = param(30.0, 's', 'double: averaging window at the end of each position',
                            min=0.0, min_open=True, max=86400.0)
    # Kalman schedule and tuning
    index_time_s: float = param(40.0, 's', 'kalman_two_position: time of the first 180 deg turn after start',
                                min=0.0, max=86400.0)
    index_count: int = param(1, '1', 'kalman_two_position: number of 180 deg turns (1: two positions; more: '
                             'multi-position, each turn index_period_s after the one before)', min=1, max=100)
    index_period_s: float = param(180.0, 's', "kalman_two_position: time from one turn's start to the next's "
                                  '(with index_count > 1)', min=1.0, max=86400.0)
    duration_s: float = param(900.0, 's', 'alignment deadline: not aligned by then is a failure '
                              '(the estimate goes on)', min=0.0, min_open=True, max=864000.0)
    tilt_sigma_rad: float = param(0.0, 'rad', 'Kalman: std of the tilt measurement it assumes; '
                                  "0 = tilt_noise_rad (the sensor's)", min=0.0, max=0.1)
    velocity_sigma_m_s: float = param(0.0, 'm/s', 'Kalman: std of the velocity measurement it assumes; '
                                      "0 = velocity_noise_m_s (the sensor's)", min=0.0, max=100.0)
    drift_prior_deg_h: float = param(3.0, 'deg/h', 'Kalman: prior std of the systematic x/y drifts',
                                     min=0.0, min_open=True, max=1000.0)
    accel_bias_prior_g: float = param(1e-4, 'g', 'two-position Kalman: prior std of the accelerometer '
                                      'biases (the turn makes them observable)', min=0.0, min_open=True,
                                      max=0.1)
    azimuth_drift_deg_h: float = param(0.3, 'deg/h', 'uncompensated azimuth drift allowed for '
                                       "(prior std of the two-position filter's azimuth-drift state, at "
                                       'least |drift_z_deg_h|; process noise on the Earth rate of the '
                                       'one-position filter)', min=0.0, max=100.0)
    azimuth_jitter_deg: float = param(0.03, 'deg', 'RMS platform azimuth jitter the estimator cannot '
                                      'see (residual of the vehicle swing); added to the heading sigma',
                                      min=0.0, max=45.0)
    vehicle_wander_deg_rt_h: float = param(0.0, 'deg/sqrt(h)', "two-position Kalman: random walk of the "
                                           "vehicle's mean heading (0: parked, its heading constant and "
                                           'its swing zero-mean; a heading change restarts the alignment)',
                                           min=0.0, max=1000.0)
    parked_window_s: float = param(30.0, 's', 'two-position Kalman: the gimbal readings are averaged over '
                                   "windows this long, and the parked vehicle's heading ties each window's "
                                   'platform azimuth to the others', min=1.0, max=3600.0)
    aligned_sigma_deg: float = param(0.1, 'deg', 'phase becomes aligned once the heading sigma is below',
                                     min=0.0, min_open=True, max=180.0)
    # integrity: gating, consistency monitor, gaps
    innovation_gate: float = param(5.0, '1', 'Kalman: a measurement whose innovation exceeds this many '
                                   'of its sigmas (Mahalanobis distance) is rejected', min=2.0, max=100.0)
    monitor_window_s: float = param(30.0, 's', 'Kalman: sliding window of the normalised-innovation '
                                    'consistency monitor', min=2.0, max=3600.0)
    monitor_restart_s: float = param(60.0, 's', 'Kalman: an inconsistency that lasts this long restarts '
                                     'the alignment', min=1.0, max=3600.0)
    max_gap_s: float = param(10.0, 's', 'a gap between samples longer than this restarts the alignment '
                             '(shorter ones are bridged by the model, with the unseen motion as noise)',
                             min=0.0, min_open=True, max=3600.0)
    double_estimate: str = param('fit', '', "double: each position's steady integrator output from 'fit' "
                                 "(the levelling loop's known response fitted to the whole position, swing "
                                 "compensated; default) or 'window' (the paper's mean over the last "
                                 'window_s)',
                                 choices=DOUBLE_ESTIMATES, read_only=True)

    # what the estimators' linear model of eq. 1 is good for, whatever the sensors' noise:
    # a noise-free platform does not make a linearised filter exact
    MODEL_TILT_SIGMA_RAD = 1e-7
    MODEL_VELOCITY_SIGMA_M_S = 1e-3

    @property
    def tilt_sigma(self) -> float:
        """The tilt reading std the filter assumes [rad] (its own, or the sensor's; at least the
        model's fidelity, ``MODEL_TILT_SIGMA_RAD``)."""
        return max(self.tilt_sigma_rad or self.tilt_noise_rad, self.MODEL_TILT_SIGMA_RAD)

    @property
    def velocity_sigma(self) -> float:
        """The velocity reading std the filter assumes [m/s] (its own, or the sensor's; at least
        the model's fidelity, ``MODEL_VELOCITY_SIGMA_M_S``)."""
        return max(self.velocity_sigma_m_s or self.velocity_noise_m_s, self.MODEL_VELOCITY_SIGMA_M_S)

    @property
    def index_times_s(self) -> list[float]:
        """When each turn of the Kalman schedule starts if none is late, elapsed time [s]."""
        return [self.index_time_s + k * self.index_period_s for k in range(self.index_count)]

    def check(self) -> None:
        if self.window_s > min(self.position1_time_s, self.position2_time_s):
            raise ParameterError('window_s', self.window_s, 'must not exceed the time in a position')
        # a turn lasts ceil(180 / (slew h)) steps; the next may start one step after it ends
        turn_s = max(1, math.ceil(180.0 / (self.slew_rate_deg_s * self.step_s) - 1e-9)) * self.step_s
        if self.index_count > 1 and self.index_period_s < turn_s + self.step_s:
            raise ParameterError('index_period_s', self.index_period_s,
                                 f'a turn lasts {turn_s:g} s at slew_rate_deg_s = {self.slew_rate_deg_s:g}: '
                                 f'the next cannot start before {turn_s + self.step_s:g} s')


@dataclass(frozen=True)
class AlignmentNodeParams(Schema):
    """Parameters of the alignment node itself (frames, timeouts, reporting)."""
    frame_id: str = param(VEHICLE_FRAME, '', 'frame_id of alignment/heading (the vehicle)',
                          read_only=True)
    qos_depth: int = param(QOS_DEPTH, '1', 'history depth of the sensor subscriptions (as the '
                           'simulator publishes)', min=1, max=1000000, read_only=True)
    stale_timeout_s: float = param(5.0, 's', 'a sensor topic is stale after this much time of its '
                                   'stamps (or of /clock) without a usable message while the others '
                                   'arrive', min=0.0, min_open=True, max=3600.0)
    stale_wall_timeout_s: float = param(5.0, 's', 'a sensor topic is stale after this much wall-clock '
                                        'time without a usable message', min=0.0, min_open=True, max=3600.0)
    hold_wall_s: float = param(0.25, 's', 'a complete sample is used once every sensor topic has '
                               'delivered a later stamp (a second message of its stamp meanwhile '
                               'drops it), or after this much wall-clock time without a sensor '
                               "message (a stream's end)", min=0.0, max=60.0, read_only=True)
    max_future_s: float = param(2.0, 's', 'on sim time, a message stamped more than this ahead of '
                                '/clock is rejected (it was in flight when the clock jumped back)',
                                min=0.0, max=3600.0)
    diagnostics_period_s: float = param(1.0, 's', 'period of /diagnostics in node-clock time',
                                        min=0.01, max=3600.0)
    roll_pitch_sigma_deg: float = param(1.0, 'deg', 'sigma given to roll and pitch in '
                                        'alignment/heading (not measured: the vehicle is taken level)',
                                        min=0.0, min_open=True, max=180.0)
    unaligned_sigma_deg: float = param(180.0, 'deg', 'yaw sigma given in alignment/heading until the '
                                       'alignment is aligned', min=0.0, min_open=True, max=1e6)
    index_retry_s: float = param(5.0, 's', 'a refused or unreachable platform/index is tried again '
                                 'after this much (sim) time', min=0.01, max=3600.0)
    index_reply_timeout_s: float = param(2.0, 's', 'a platform/index call without a reply after '
                                         'this much node-clock (/clock) time counts as lost and is '
                                         'tried again at once (a lost reply costs this, not '
                                         'index_retry_s)',
                                         min=0.01, max=3600.0)
    index_attempts: int = param(3, '1', 'platform/index calls before the turn is given up',
                                min=1, max=100)
    sensor_frame_id: str = param(PLATFORM_FRAME, '', 'frame_id the tilt and velocity messages must '
                                 'carry (others are rejected)', read_only=True)
