"""Azimuth estimators, batched along a leading run axis.

All estimators consume the same readings (accelerometer angles, integrator outputs,
gimbal angle and rate) one sample at a time, for ``B`` runs at once, and expose the
estimated azimuth of the platform y axis in its *current* position, its sigma and the
horizontal drift estimates.  The vehicle heading follows from the gimbal reading:
``heading = platform_azimuth - gimbal_angle`` (:meth:`Estimator.heading`).

* :class:`SingleGyrocompass` -- ``chi = atan2(Vy, Vx)``, for comparison; biased by
  the east drift (``~ e_E / (u cos lat)``).
* :class:`DoubleGyrocompass` -- the paper's two-position method: settle, average ``V``
  over a window, turn 180 deg, settle, average, then ``chi = atan2(Vy1 - Vy2,
  Vx1 - Vx2)`` and the drifts from the half-sums, with the channel assignment that
  follows from eq. 1: ``ebar_x = (Vy1 + Vy2) / 2R``, ``ebar_y = -(Vx1 + Vx2) / 2R``
  (the paper swaps them).  The azimuth drift needs no compensation here: the platform
  is held to the vehicle by the angle sensor (see ``core.platform``), which bounds
  the azimuth drift's effect to ``ez tau``; the limit is half the indexing error.
* :class:`KalmanEstimator` -- the 10-state filter of eq. 2 (``core.kalman_model``),
  variant ``consistent`` or ``paper``; with ``two_position=True`` it runs through a
  180 deg turn with the turn in the model, which makes every state observable.

The Kalman filters of a batch share one covariance (the runs share the filter model
and the measurement schedule); filterpy's ``predict``/``update`` propagate it and
give the gain, which is applied to every run's state.  With ``B = 1`` this is the
ordinary filter.
"""
from __future__ import annotations

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update

from . import kalman_model as km
from .params import ARCMIN, DEG, EARTH_RADIUS, EARTH_RATE, AlignmentParams
from .platform import turn_steps

# the gimbal turns at the slew rate; the vehicle swing moves the reading far slower
_TURN_RATE_FRACTION = 0.5
UNALIGNED_SIGMA = np.pi   # sigma reported before an estimate exists


def wrap_pi(angle):
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


class Estimator:
    """Common interface: feed samples with :meth:`update`, read the estimate.

    Attributes
    ----------
    platform_azimuth : ndarray (B,)
        Azimuth of the platform y axis in its current position [rad] (nan before an
        estimate exists).
    azimuth_sigma : ndarray (B,)
        Its standard deviation [rad].
    drift, drift_sigma : ndarray (B, 2)
        Horizontal systematic drift estimates and sigmas, platform axes [rad/s].
    phase : str
        ``levelling``, ``position1``, ``turning``, ``position2``, ``aligned`` or ``done``.
    """

    name = 'estimator'
    needs_index = False

    def __init__(self, p: AlignmentParams, batch: int = 1):
        self.p = p
        self.B = batch
        self.u_N = EARTH_RATE * np.cos(p.latitude_deg * DEG)
        self.slew = p.slew_rate_deg_s * DEG
        self.n_turn = turn_steps(p.slew_rate_deg_s, p.step_s)
        self.index_sigma = p.indexing_error_arcmin * ARCMIN / 2.0 / np.sqrt(3.0)
        self.jitter = p.azimuth_jitter_deg * DEG
        self.reset()

    def reset(self) -> None:
        self.t0 = None
        self.t = 0.0
        self.phase = 'levelling'
        self.index_requested = False
        self.turn_started = None   # elapsed time of the turn start
        self.turn_ended = None
        self.turn_angle = 0.0      # nominal rotation applied so far [rad]
        self.turn_sign = 0.0
        self.platform_azimuth = np.full(self.B, np.nan)
        self.azimuth_sigma = np.full(self.B, UNALIGNED_SIGMA)
        self.drift = np.full((self.B, 2), np.nan)
        self.drift_sigma = np.full((self.B, 2), np.inf)
        self.time_aligned = None

    # ------------------------------------------------------------------ helpers
    @property
    def elapsed(self) -> float:
        return 0.0 if self.t0 is None else self.t - self.t0

    def wants_index(self) -> bool:
        """True once, when the schedule wants the 180 deg turn; the caller commands it."""
        return False

    def _track_turn(self, gimbal_rate) -> float:
        """Follow the 180 deg turn from the gimbal rate; return the platform rate [rad/s].

        A sample's gimbal rate is that of the step ending at it, so a rate above half
        the slew rate says the platform turned since the previous sample.  The turn is
        modelled as the nominal 180 deg over ``turn_steps`` steps (the servo's own
        error, up to the indexing error, is unknown to the estimator).  Runs of a batch
        share the schedule; they may differ by the servo error at the very end of a
        turn, so the majority decides.
        """
        rate = np.asarray(gimbal_rate, float)
        turning = np.mean(np.abs(rate) > _TURN_RATE_FRACTION * self.slew) > 0.5
        if turning:
            if self.turn_started is None:
                self.turn_started = self.elapsed
                self.turn_sign = float(np.sign(np.mean(rate)))
                self.phase = 'turning'
            if self.turn_ended is None:
                self.turn_angle += np.pi / self.n_turn
                return self.turn_sign * np.pi / (self.n_turn * self.p.step_s)
        elif self.turn_started is not None and self.turn_ended is None:
            self.turn_ended = self.elapsed
        return 0.0

    def _mark_aligned(self) -> None:
        if self.time_aligned is None and np.all(self.azimuth_sigma < self.p.aligned_sigma_deg * DEG):
            self.time_aligned = self.elapsed
            self.phase = 'aligned'

    def heading(self, gimbal_angle) -> np.ndarray:
        """Vehicle heading, clockwise from north in [0, 2 pi): platform azimuth - gimbal."""
        return np.mod(self.platform_azimuth - np.asarray(gimbal_angle), 2.0 * np.pi)

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate) -> None:
        raise NotImplementedError


class _WindowMean:
    """Running mean of V and of the gimbal reading over a time window, per run."""

    def __init__(self, batch):
        self.n = 0
        self.v = np.zeros((batch, 2))
        self.v2 = np.zeros((batch, 2))

    def add(self, velocity):
        self.n += 1
        self.v += velocity
        self.v2 += velocity ** 2

    @property
    def mean(self):
        return self.v / max(self.n, 1)

    @property
    def sem(self):
        """Standard error of the mean (white-noise assumption)."""
        n = max(self.n, 2)
        var = np.maximum(self.v2 / n - (self.v / n) ** 2, 0.0)
        return np.sqrt(var / (n - 1))


class SingleGyrocompass(Estimator):
    """``chi = atan2(Vy, Vx)`` over a trailing window; blind to the east drift."""

    name = 'single'

    def reset(self):
        super().reset()
        self._win = []

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        self.t0 = t if self.t0 is None else self.t0
        self.t = t
        n = max(1, int(round(self.p.window_s / self.p.step_s)))
        self._win.append(np.asarray(velocity, float))
        del self._win[:-n]
        if self.elapsed < self.p.position1_time_s - self.p.window_s:
            return
        v = np.mean(self._win, axis=0)
        self.platform_azimuth = np.arctan2(v[:, 1], v[:, 0])
        # the east drift is indistinguishable from heading: sigma is the drift prior's
        self.azimuth_sigma = np.full(self.B, np.arctan(self.p.drift_prior_deg_h * DEG / 3600.0 / self.u_N))
        self.phase = 'position1'


class DoubleGyrocompass(Estimator):
    """Two-position (double) analytic gyrocompassing of the paper, batched."""

    name = 'double'
    needs_index = True

    def reset(self):
        super().reset()
        self.w1 = _WindowMean(self.B)
        self.w2 = _WindowMean(self.B)

    def wants_index(self) -> bool:
        if not self.index_requested and self.elapsed >= self.p.position1_time_s:
            self.index_requested = True
            return True
        return False

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        self.t0 = t if self.t0 is None else self.t0
        self.t = t
        velocity = np.asarray(velocity, float)
        self._track_turn(gimbal_rate)
        P1, P, W = self.p.position1_time_s, self.p.position2_time_s, self.p.window_s
        e = self.elapsed
        if self.turn_started is None:
            if e >= P1 - W and not self.index_requested:
                self.phase = 'position1'
                self.w1.add(velocity)
            return
        if self.turn_ended is None:
            return
        e2 = e - self.turn_ended
        if self.phase == 'turning':
            self.phase = 'position2'
        if P - W <= e2 < P:
            self.w2.add(velocity)
        elif e2 >= P and self.phase == 'position2':
            self._solve()

    def _solve(self):
        v1, v2 = self.w1.mean, self.w2.mean
        R = EARTH_RADIUS
        chi1 = np.arctan2(v1[:, 1] - v2[:, 1], v1[:, 0] - v2[:, 0])
        self.platform_azimuth = wrap_pi(chi1 + np.pi)          # now in position 2
        self.drift = np.stack([(v1[:, 1] + v2[:, 1]) / (2 * R), -(v1[:, 0] + v2[:, 0]) / (2 * R)], axis=1)
        # sigma: half the indexing error (uniform), the unseen jitter, window noise
        sem = np.hypot(self.w1.sem, self.w2.sem)                 # (B, 2) of the difference
        noise = np.hypot(sem[:, 0], sem[:, 1]) / np.sqrt(2.0) / (2 * R * self.u_N)
        self.azimuth_sigma = np.sqrt(self.index_sigma ** 2 + self.jitter ** 2 + noise ** 2)
        gm = self.p.random_drift_sigma_deg_h * DEG / 3600.0
        self.drift_sigma = np.sqrt((sem / (2 * R)) ** 2 + gm ** 2)[:, ::-1]
        self.phase = 'done'
        self._mark_aligned()
        self.phase = 'done'


class KalmanEstimator(Estimator):
    """The 10-state Kalman estimator of eq. 2, single- or two-position.

    Parameters
    ----------
    p : AlignmentParams
    batch : int
    variant : {'consistent', 'paper'}
    two_position : bool
        Run through a 180 deg turn at ``index_time_s`` (consistent model only).
    """

    name = 'kalman'

    def __init__(self, p: AlignmentParams, batch: int = 1, variant: str | None = None,
                 two_position: bool = False):
        self.variant = variant or p.kalman_variant
        self.two_position = two_position
        if two_position and self.variant != 'consistent':
            raise ValueError('the two-position filter needs the consistent model')
        self.needs_index = two_position
        self.name = 'kalman_two_position' if two_position else f'kalman_{self.variant}'
        self.F, self.Q = km.transition(p, self.variant)
        if two_position:
            self.F, self.Q = km.transition(p, 'consistent', accel_bias=True)
            rate = np.pi / (turn_steps(p.slew_rate_deg_s, p.step_s) * p.step_s)
            self.F_turn = {s: km.transition(p, 'consistent', s * rate, accel_bias=True) for s in (-1, 1)}
        self.n = self.F.shape[0]
        self.H = km.measurement_matrix(self.n)
        self.Rm = km.measurement_noise(p)
        super().__init__(p, batch)

    def reset(self):
        super().reset()
        self._command = 0.0
        self.x = None      # (n, B) states of all runs
        self.P = None      # (10, 10) shared covariance

    def _init(self, tilt, velocity):
        p = self.p
        self.x = np.zeros((self.n, self.B))
        self.x[0:2] = np.asarray(tilt, float).T
        self.x[2:4] = np.asarray(velocity, float).T
        drift = p.drift_prior_deg_h * DEG / 3600.0
        gm = p.random_drift_sigma_deg_h * DEG / 3600.0
        sd = [10 * p.tilt_sigma_rad] * 2 + [10 * p.velocity_sigma_m_s] * 2 + [self.u_N] * 2 + [drift] * 2 + [gm] * 2
        sd += [p.accel_bias_prior_g] * 2 if self.n == km.N_BIAS_STATE else []
        self.P = np.diag(np.square(sd))

    def wants_index(self) -> bool:
        if self.two_position and not self.index_requested and self.elapsed >= self.p.index_time_s:
            self.index_requested = True
            return True
        return False

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        if self.t0 is None:
            self.t0 = self.t = t
            self._init(tilt, velocity)
            self.phase = 'position1'
        else:
            # predict from the previous sample, with the platform rate of that step
            self.t = t
            rate = self._track_turn(gimbal_rate) if self.two_position else 0.0
            F, Q = self.F_turn[int(np.sign(rate))] if rate else (self.F, self.Q)
            command = self.turn_sign * self.turn_angle        # nominal gimbal angle now
            if self.two_position and self.p.azimuth_stabilisation_tau_s > 0:
                # the azimuth loop turns the platform towards the commanded gimbal angle at
                # -(reading - command) / tau (the residual of the vehicle swing), which
                # rotates the tilt (and, through k_n, steps V): over the step, the trapezoid
                # of the two readings, known to the change of the rate.  The Earth-rate
                # states are left alone: the loop's mean rate is the unknown azimuth drift
                # it balances, so integrating it would walk the heading; the residual
                # azimuth jitter enters the heading sigma instead.
                w0 = self._azimuth_rate(self._gimbal, self._command)
                w1 = self._azimuth_rate(gimbal_angle, command)
                h = self.p.step_s
                F = km.rotation((w0 + w1) / 2 * h, self.p.k_n_m_s, self.n, tilt_only=True) @ F
                dQ = km.rotation_uncertainty(self.x, 0.0, abs(w1 - w0) * h / 2, self.p.k_n_m_s)
                dQ[4:6, :] = dQ[:, 4:6] = 0.0
                Q = Q + dQ
            self._command = command
            self.x = F @ self.x
            _, self.P = kf_predict(np.zeros((self.n, 1)), self.P, F, Q)
            if rate and self.turn_angle >= np.pi - 1e-9:
                # the servo stops within the indexing error of the nominal 180 deg
                self.P = self.P + km.rotation_uncertainty(self.x, 0.0, 2 * self.index_sigma, self.p.k_n_m_s)
            if self.phase == 'turning' and self.turn_ended is not None:
                self.phase = 'position2'
        self._gimbal = np.asarray(gimbal_angle, float)
        z = np.vstack([np.asarray(tilt, float).T, np.asarray(velocity, float).T])   # (4, B)
        _, self.P, _, K, _, _ = kf_update(np.zeros((self.n, 1)), self.P, np.zeros((km.N_MEAS, 1)),
                                          self.Rm, self.H, return_all=True)
        self.x = self.x + K @ (z - self.H @ self.x)
        self._publish_estimate()

    def _azimuth_rate(self, gimbal_angle, command: float) -> float:
        """Platform azimuth rate from the azimuth loop: -(gimbal - commanded) / tau."""
        error = wrap_pi(np.asarray(gimbal_angle, float) - command)
        return float(np.mean(error)) / -self.p.azimuth_stabilisation_tau_s

    def _publish_estimate(self):
        u_xi, u_eta = self.x[4], self.x[5]
        self.platform_azimuth = np.arctan2(-u_xi, u_eta)
        r2 = np.maximum(u_xi ** 2 + u_eta ** 2, (1e-3 * self.u_N) ** 2)   # no estimate yet: sigma huge
        J = np.stack([-u_eta / r2, u_xi / r2])                     # d chi / d (u_xi, u_eta), (2, B)
        Pu = self.P[4:6, 4:6]
        var = np.einsum('ib,ij,jb->b', J, Pu, J)
        if self.two_position and self.turn_started is not None:
            var = var + self.index_sigma ** 2                      # the turn's unknown servo error
        self.azimuth_sigma = np.sqrt(var + self.jitter ** 2)
        self.drift = self.x[6:8].T.copy()
        self.drift_sigma = np.broadcast_to(np.sqrt(np.diag(self.P)[6:8]), (self.B, 2)).copy()
        if self.elapsed <= self.p.duration_s:
            self._mark_aligned()


def make_estimator(p: AlignmentParams, batch: int = 1, method: str | None = None) -> Estimator:
    """The estimator for ``method`` (default ``p.method``)."""
    method = method or p.method
    if method == 'double':
        return DoubleGyrocompass(p, batch)
    if method == 'single':
        return SingleGyrocompass(p, batch)
    if method == 'kalman':
        return KalmanEstimator(p, batch)
    if method == 'kalman_two_position':
        return KalmanEstimator(p, batch, 'consistent', two_position=True)
    raise ValueError(f"unknown method '{method}'")
