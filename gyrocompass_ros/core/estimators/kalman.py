"""The Kalman estimator of eq. 2: its cycle (predict, gate, monitor, publish), one covariance per run.

What a filter variant is -- its states, prior, transition and noise, how it propagates
an interval and how the heading follows from its state -- is its model's
(``kalman_models``: :class:`StationaryModel`, :class:`PaperModel`; ``kalman_turning``:
:class:`TurningModel`).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import gammaincinv

from .. import compiled
from .. import kalman_batch as kb
from .. import kalman_model as km
from ..compiled import kernel
from ..params import AlignmentParams
from .base import UNALIGNED_SIGMA, Estimator, is_turning
from .kalman_models import KalmanModel, Motion, PaperModel, StationaryModel
from .kalman_parked import ParkedModel


@lru_cache(maxsize=None)
def _nis_bound(confidence: float, dof: int) -> float:
    """Upper bound of a chi-square variable with ``dof`` degrees of freedom, over ``dof``.

    ``2 gammaincinv(dof / 2, confidence)`` is what ``scipy.stats.chi2.ppf`` computes (bit
    for bit), without importing scipy.stats (half a second of a node's start)."""
    return float(2.0 * gammaincinv(dof / 2, confidence) / dof)


class KalmanEstimator(Estimator):
    """A Kalman filter of eq. 2 with the model ``model``, one covariance per run.

    Parameters
    ----------
    p : AlignmentParams
    batch : int
    model : type of KalmanModel
        The variant: :class:`~.kalman_models.StationaryModel` (one position, the derived
        eq. 2), :class:`~.kalman_models.PaperModel` (as printed), or
        :class:`~.kalman_turning.TurningModel` (through ``index_count`` 180 deg turns, the
        first at ``index_time_s``, each later one ``index_period_s`` after the one before).

    Notes
    -----
    Every interval is propagated by the model over its own length ``dt`` (transitions
    cached per distinct interval).

    Integrity: every scalar measurement is gated by its normalised innovation
    (``innovation_gate``); the normalised innovation squared over ``monitor_window_s``
    is checked against its chi-square bound, and while it fails (``inconsistent``) the
    heading sigma is inflated by the square root of the ratio and the filter does not
    declare itself aligned; a failure that lasts ``monitor_restart_s``, a non-finite
    state or covariance, a gap longer than ``max_gap_s``, a turn that began inside a
    gap (a turning model) or a platform that moved more than a still model allows
    restarts the alignment, with the reason in :attr:`events`.  The attributes
    ``x_prior``, ``y`` (innovations), ``S`` (their variances) and ``nis`` are those of
    the last sample, as filterpy exposes them.
    """

    _MONITOR_CONFIDENCE = 0.999
    _MAX_REJECTED_IN_ROW = 3          # then the measurement is used whatever its innovation

    def __init__(self, p: AlignmentParams, batch: int = 1, model: type[KalmanModel] | None = None):
        self.model = (model or self.model_for(p))(p, batch)
        self.name = self.model.name
        self.variant = self.model.variant
        self.needs_index = self.model.follows_turns
        self.n = self.model.n
        self.window = max(2, int(round(p.monitor_window_s / p.step_s)))
        super().__init__(p, batch)

    # ------------------------------------------------------------------ what a method answers
    @classmethod
    def model_for(cls, p: AlignmentParams) -> type[KalmanModel]:
        """The model ``kalman`` runs: ``kalman_variant``'s."""
        return PaperModel if p.kalman_variant == 'paper' else StationaryModel

    @classmethod
    def turn_times(cls, p: AlignmentParams) -> list[float] | None:
        return cls.model_for(p).turn_times(p)

    @classmethod
    def label(cls, p: AlignmentParams) -> str:
        return cls.model_for(p).name

    @classmethod
    def model_variant(cls, p: AlignmentParams) -> str:
        return cls.model_for(p).variant

    @classmethod
    def follows_any_turn(cls, p: AlignmentParams) -> bool:
        return cls.model_for(p).follows_turns

    @classmethod
    def prior_sd(cls, p: AlignmentParams) -> list[float]:
        return cls.model_for(p).prior_sd(p)

    def reset(self):
        super().reset()
        self.model.reset()
        self._gimbal = None
        self.x = None      # (B, n) states
        self.P = None      # (B, n, n) covariances
        self.x_prior = None
        self.y = np.full((self.B, km.N_MEAS), np.nan)
        self.S = np.full((self.B, km.N_MEAS), np.nan)
        self.nis = np.full(self.B, np.nan)
        self._rejected_in_row = np.zeros((self.B, km.N_MEAS), int)
        self._nis_window = np.zeros((self.window, self.B))
        self._rej_window = np.zeros((self.window, self.B))
        self._monitor_n = 0
        self.inconsistent = np.zeros(self.B, bool)
        self.inflation = np.ones(self.B)
        self._bad_since = np.full(self.B, np.nan)

    def _init(self, tilt, velocity, runs=None):
        """Initial state from the readings (all runs, or the runs of mask ``runs``)."""
        x = np.zeros((self.B, self.n))
        x[:, km.ALPHA] = tilt
        x[:, km.VEL] = velocity
        P0 = np.diag(np.square(self.model.prior_sd(self.p)))
        if runs is None:
            self.x = x
            shared = 1 if self.model.shared_covariance else self.B
            self.P = np.broadcast_to(P0, (shared, self.n, self.n)).copy()
            return
        if self.P.shape[0] != self.B:
            self.P = np.broadcast_to(self.P, (self.B, self.n, self.n)).copy()
        self.x[runs] = x[runs]
        self.P[runs] = P0
        self.model.restart_runs(runs)
        self._nis_window[:, runs] = 0.0
        self._rej_window[:, runs] = 0.0
        self.inconsistent[runs] = False
        self.inflation[runs] = 1.0
        self._bad_since[runs] = np.nan

    def wants_index(self) -> bool:
        p = self.p
        return self.needs_index and self._schedule_wants(p.index_time_s, p.index_count, p.index_period_s)

    # ------------------------------------------------------------------ the filter
    def _restart(self, reason: str, runs=None, sample=None) -> None:
        """Start again: every run (a full reset, the schedule too) or the runs of mask ``runs``."""
        self.restarts += 1
        which = '' if runs is None or self.B == 1 else f' ({int(np.sum(runs))} of {self.B} runs)'
        self.events.append(f'restarted at t = {self.t:.1f} s{which}: {reason}')
        if runs is None or self.B == 1 or np.all(runs):
            self.reset()
            if sample is not None:
                self.update(*sample)
            return
        tilt, velocity = sample[1], sample[2]
        self._init(np.asarray(tilt, float), np.asarray(velocity, float), runs)

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        sample = (t, tilt, velocity, gimbal_angle, gimbal_rate)
        tilt = np.asarray(tilt, float)
        velocity = np.asarray(velocity, float)
        gimbal_angle = np.asarray(gimbal_angle, float)
        if self.t0 is None:
            # the first sample at rest defines the initial state, in whichever position
            if np.mean(is_turning(gimbal_rate, self.p.slew_rate_deg_s)) > 0.5:
                self.phase = 'waiting'
                return
            self.t0 = self.t = t
            self._track_turn(gimbal_rate, gimbal_angle)
            self._init(tilt, velocity)
            self.phase = 'position1'
        else:
            dt = t - self.t
            if not dt > 0.0:
                raise ValueError(f'sample at {t} s is not after the previous one at {self.t} s')
            if dt > self.p.max_gap_s:
                self._restart(f'a gap of {dt:.1f} s in the input (max_gap_s = {self.p.max_gap_s:g} s)',
                              sample=sample)
                return
            self.t = t
            step = self._track_turn(gimbal_rate, gimbal_angle)
            if not self.model.follows_turns:
                moved = self._watch_motion(dt, gimbal_angle, self.command)
                if moved.any():
                    self._motion_restarted(moved)
                    self._restart(f'the platform turned more than 4 azimuth_jitter_deg '
                                  f'({4 * self.p.azimuth_jitter_deg:g} deg) under its azimuth loop',
                                  moved, sample)
                    if self.t0 is None or self.x is None:
                        return
            elif step.start_unknown:
                self._restart('the turn began inside a gap of the input', sample=sample)
                return
            if step.lost:
                self._restart('the platform turned unseen (the gimbal reads another position)',
                              sample=sample)
                return
            motion = Motion(self._gimbal, gimbal_angle, self.command_prev, self.command)
            self.x, self.P = self.model.predict(self.x, self.P, dt, step, motion)
            if self.phase == 'turning' and not self.turning:
                self.phase = 'position2'
        self._gimbal = gimbal_angle
        self.x_prior = self.x.copy()
        z = np.concatenate([tilt, velocity], axis=1)
        # an outlier is a sample or two; a run of rejections is the model losing its way,
        # which the monitor must see (and the gate must not make worse)
        force = self._rejected_in_row >= self._MAX_REJECTED_IN_ROW
        self.x, self.P, self.y, self.S, accepted, finite = kb.update_gated(
            self.x, self.P, z, self.model.measurement_variances(tilt), self.p.innovation_gate, force,
            with_finite=True)
        self.x, self.P, moved = self.model.after_update(self.x, self.P, t, gimbal_angle, self.command,
                                                        self.turning)
        rejected = ~accepted
        self._rejected_in_row = np.where(rejected, self._rejected_in_row + 1, 0)
        self.rejected['innovation'] += int(rejected.sum())
        self.nis = np.sum(np.minimum(self.y ** 2 / self.S, self.p.innovation_gate ** 2), axis=1)
        self._monitor(rejected.sum(axis=1))
        if moved.any():
            self._restart('the vehicle is not parked: its heading changed (a window of gimbal readings '
                          f'moved more than innovation_gate = {self.p.innovation_gate:g} sigmas)',
                          moved, sample)
            if self.t0 is None or self.x is None:
                return
        lost = ~finite
        if lost.any():
            self._restart('the estimate is not finite', lost, sample)
            if self.t0 is None or self.x is None:
                return
        stuck = self.inconsistent & (self.t - self._bad_since >= self.p.monitor_restart_s)
        if stuck.any():
            self._restart(f'innovations inconsistent for {self.p.monitor_restart_s:g} s', stuck, sample)
            if self.t0 is None or self.x is None:
                return
        self._publish_estimate()

    def _monitor(self, rejected_count) -> None:
        """Normalised innovations over the sliding window against their chi-square bound."""
        k = self._monitor_n % self.window
        self._nis_window[k] = self.nis
        self._rej_window[k] = rejected_count
        self._monitor_n += 1
        n = min(self._monitor_n, self.window)
        if n < self.window // 2:
            return
        dof = km.N_MEAS * n
        bound = _nis_bound(self._MONITOR_CONFIDENCE, dof)
        if compiled.enabled():                 # one loop over the runs, the arithmetic of _monitor_numpy
            bad, bad_since, inflation = np.empty(self.B, bool), np.empty(self.B), np.empty(self.B)
            _monitor_kernel(self._nis_window, self._rej_window, float(dof), bound, self.t, self.inconsistent,
                            self._bad_since, bad, bad_since, inflation)
        else:
            bad, bad_since, inflation = _monitor_numpy(self._nis_window, self._rej_window, float(dof), bound,
                                                       self.t, self.inconsistent, self._bad_since)
        self.inconsistent, self._bad_since, self.inflation = bad, bad_since, inflation

    def _publish_estimate(self):
        x, model = self.x, self.model
        u_xi, u_eta = x[:, km.I_U_XI], x[:, km.I_U_ETA]
        # the angle sensor reads the nominal angle: heading = azimuth - reading - its error
        # (numpy's arctan2 here in both paths: it is vectorised, and not libm's to the last bit)
        done = min(abs(self.command - self.position) / np.pi, 1.0) if self.turning else 1.0
        i_new, w_new, i_old, w_old = model.sensor_error_gradient(done)
        self.platform_azimuth = np.arctan2(-u_xi, u_eta)
        if i_new >= 0:
            self.platform_azimuth = self.platform_azimuth - model.sensor_error(x, done)
        floor2 = (1e-3 * self.u_N) ** 2            # |u|^2 below it: no estimate yet, sigma huge
        jitter2 = model.heading_variance_extra() + self.reading_var
        B = self.B
        self.azimuth_sigma, self.drift, self.drift_sigma = np.empty(B), np.empty((B, 2)), np.empty((B, 2))
        publish = _publish_kernel if compiled.enabled() else _publish_numpy
        publish(x, self.P, i_new, w_new, i_old, w_old, floor2, jitter2, self.inflation, UNALIGNED_SIGMA,
                self.azimuth_sigma, self.drift, self.drift_sigma)
        if model.checks_latitude:
            # the model measures u itself: its magnitude checks the latitude
            m2 = u_xi ** 2 + u_eta ** 2
            m = np.sqrt(np.maximum(m2, floor2))
            P = self.P
            gx, gy = u_xi / m, u_eta / m
            var = (gx * gx * P[:, km.I_U_XI, km.I_U_XI] + 2 * gx * gy * P[:, km.I_U_XI, km.I_U_ETA]
                   + gy * gy * P[:, km.I_U_ETA, km.I_U_ETA])
            wrong = self._check_earth_rate(m, np.where(m2 < floor2, np.inf, var))   # no estimate: no test
            if wrong.any():
                self.inconsistent = self.inconsistent | wrong
                self.azimuth_sigma = np.where(wrong, UNALIGNED_SIGMA, self.azimuth_sigma)
        self._doubt_unrequested_turn()
        if self.elapsed <= self.p.duration_s and not self.inconsistent.any():
            self._mark_aligned()


class TwoPositionKalman(KalmanEstimator):
    """``kalman_two_position``: the Kalman filter through the schedule's turns, on a parked vehicle
    (:class:`ParkedModel`)."""

    @classmethod
    def model_for(cls, p: AlignmentParams) -> type[KalmanModel]:
        return ParkedModel


def _monitor_numpy(nis_window, rej_window, dof, bound, t, inconsistent, bad_since):
    """The monitor's test over the run axis: ``bad, bad_since, inflation`` (the reference of the kernel)."""
    ratio = nis_window.sum(axis=0) / dof
    rejected_share = rej_window.sum(axis=0) / dof
    bad = (ratio > bound) | (rejected_share > 0.05)
    bad_since = np.where(bad & ~inconsistent, t, bad_since)
    bad_since = np.where(bad, bad_since, np.nan)
    inflation = np.where(bad, np.sqrt(np.maximum(ratio, 1.0) / (1.0 - np.minimum(rejected_share, 0.9))), 1.0)
    return bad, bad_since, inflation


def _publish_numpy(x, P, i_new, w_new, i_old, w_old, floor2, jitter2, inflation, unaligned, sigma, drift,
                   drift_sigma):
    """The published sigma and drifts over the run axis, into the outputs (the reference of the kernel)."""
    B, n = x.shape
    u_xi, u_eta = x[:, km.I_U_XI], x[:, km.I_U_ETA]
    r2 = np.maximum(u_xi ** 2 + u_eta ** 2, floor2)
    # var = J P J^T over the non-zero entries of the heading's gradient J (4, 5 and
    # the two sensor errors): a few (B,) products instead of a (B, n, n) contraction
    J = {km.I_U_XI: -u_eta / r2, km.I_U_ETA: u_xi / r2}
    if i_new >= 0:
        J[i_new] = w_new
        J[i_old] = w_old
    P = np.broadcast_to(P, (B, n, n))
    var = 0.0
    for i, Ji in J.items():
        PJ = 0.0
        for j, Jj in J.items():
            PJ = PJ + P[:, i, j] * Jj
        var = var + Ji * PJ
    # no Earth-rate estimate yet (u = 0 at the first sample): the heading is undefined,
    # not known to the jitter (J = 0 there would mark the filter aligned at t = 0)
    var = np.where(u_xi ** 2 + u_eta ** 2 < floor2, unaligned ** 2, var)
    sigma[:] = np.minimum(np.sqrt(var + jitter2) * inflation, unaligned)
    drift[:] = x[:, km.DRIFT]
    drift_sigma[:] = np.sqrt(np.diagonal(P, axis1=1, axis2=2)[:, km.DRIFT])


def _monitor_kernel_py(nis_window, rej_window, dof, bound, t, inconsistent, bad_since, bad, bad_since_out,
                       inflation):
    """``KalmanEstimator._monitor``'s test, run by run, into ``bad``, ``bad_since_out``, ``inflation`` (B,).

    The windows (W, B) are summed over the rows in order, as numpy sums axis 0 of a
    C-ordered array (equal bit for bit); ``np.maximum``/``np.minimum`` keep a NaN.
    """
    W, B = nis_window.shape
    s_nis = np.zeros(B)                 # the sums row by row (contiguous), each run's over k ascending
    s_rej = np.zeros(B)
    for k in range(W):
        for b in range(B):
            s_nis[b] += nis_window[k, b]
            s_rej[b] += rej_window[k, b]
    for b in range(B):
        ratio = s_nis[b] / dof
        share = s_rej[b] / dof
        is_bad = (ratio > bound) or (share > 0.05)
        bad[b] = is_bad
        since = t if (is_bad and not inconsistent[b]) else bad_since[b]
        bad_since_out[b] = since if is_bad else np.nan
        if is_bad:
            r = ratio if (ratio >= 1.0 or ratio != ratio) else 1.0
            q = share if (share <= 0.9 or share != share) else 0.9
            inflation[b] = np.sqrt(r / (1.0 - q))
        else:
            inflation[b] = 1.0


_U_XI, _U_ETA, _DRIFT_X = km.I_U_XI, km.I_U_ETA, km.I_DRIFT_X     # compile-time constants of the kernel


def _publish_kernel_py(x, P, i_new, w_new, i_old, w_old, floor2, jitter2, inflation, unaligned, sigma, drift,
                       drift_sigma):
    """``KalmanEstimator._publish_estimate``'s sigma and drifts, run by run (equal bit for bit).

    ``x`` (B, n), ``P`` (B or 1, n, n); the heading's gradient is ``-u_eta / |u|^2``,
    ``u_xi / |u|^2`` on the Earth rate and ``w_new``, ``w_old`` on the sensor-error states
    ``i_new``, ``i_old`` (-1: none); outputs ``sigma`` (B,), ``drift``, ``drift_sigma`` (B, 2).
    """
    B = x.shape[0]
    idx = np.array([_U_XI, _U_ETA, i_new, i_old])
    k = 4 if i_new >= 0 else 2
    J = np.empty(4)
    for b in range(B):
        pb = 0 if P.shape[0] == 1 else b
        u_xi, u_eta = x[b, _U_XI], x[b, _U_ETA]
        uu = u_xi ** 2 + u_eta ** 2
        r2 = uu if (uu >= floor2 or uu != uu) else floor2
        J[0], J[1], J[2], J[3] = -u_eta / r2, u_xi / r2, w_new, w_old
        # J P J^T over J's non-zero entries, summed in the numpy path's order
        var = 0.0
        for i in range(k):
            pj = 0.0
            for j in range(k):
                pj = pj + P[pb, idx[i], idx[j]] * J[j]
            var = var + J[i] * pj
        if uu < floor2:
            var = unaligned ** 2
        sg = np.sqrt(var + jitter2) * inflation[b]
        sigma[b] = sg if (sg <= unaligned or sg != sg) else unaligned
        for i in range(2):
            drift[b, i] = x[b, _DRIFT_X + i]
            drift_sigma[b, i] = np.sqrt(P[pb, _DRIFT_X + i, _DRIFT_X + i])


_monitor_kernel = kernel(reference=_monitor_numpy)(_monitor_kernel_py)
_publish_kernel = kernel(reference=_publish_numpy)(_publish_kernel_py)
