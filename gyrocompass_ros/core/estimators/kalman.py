"""The Kalman estimator of eq. 2: single-, two- and multi-position, one covariance per run."""
from __future__ import annotations

from collections import Counter
from functools import lru_cache

import numpy as np
from scipy.special import gammaincinv

from .. import kalman_batch as kb
from .. import kalman_model as km
from ..angles import wrap_pi
from ..params import AlignmentParams
from ..platform import azimuth_loop_gain, loop_motion
from ..units import ARCMIN, DEG
from .base import UNALIGNED_SIGMA, Estimator, TurnStep, is_turning


@lru_cache(maxsize=None)
def _nis_bound(confidence: float, dof: int) -> float:
    """Upper bound of a chi-square variable with ``dof`` degrees of freedom, over ``dof``.

    ``2 gammaincinv(dof / 2, confidence)`` is what ``scipy.stats.chi2.ppf`` computes (bit
    for bit), without importing scipy.stats (half a second of a node's start)."""
    return float(2.0 * gammaincinv(dof / 2, confidence) / dof)


class KalmanEstimator(Estimator):
    """The Kalman estimator of eq. 2, single- or two-position, one covariance per run.

    Parameters
    ----------
    p : AlignmentParams
    batch : int
    variant : {'consistent', 'paper'}
    two_position : bool
        Run through 180 deg turns (consistent model only): ``index_count`` of them, the
        first at ``index_time_s``, each later one ``index_period_s`` after the one before
        (one turn: two positions; more: multi-position, each turn's servo error a state
        while it matters).

    Notes
    -----
    The single-position filters have the 10 states of eq. 2.  The two-position filter
    adds four, each because the turn makes it matter:

    * the accelerometer biases ``b``: a turn rotates the tilt but not the body-fixed
      bias, so without them the ``2 b`` step at a 180 deg turn is unexplained (~1 deg);
    * the angle sensor's error ``delta`` in the current position (true minus reading,
      prior: uniform within the indexing error): the platform stops a turn at the
      nominal angle + ``delta`` while the sensor reads the nominal angle, and the
      heading subtracts it from the reading.  When a turn begins the old position's
      error is undone (the platform is modelled as at the nominal angle) and the state
      gets a fresh prior for the new position's; the new error is spread over the
      turn at its constant rate.  Every later turn of a multi-position schedule does
      the same (each position has its own error, as in ``core.platform``), so two
      states serve any number of turns;
    * the azimuth drift ``e_z``: the platform follows the azimuth loop, which turns it at
      ``-(reading - command) / tau - e_z - coupling`` (the residual of the vehicle
      swing, seen in the gimbal reading, less the drift the loop balances and the
      tilt's coupling into the azimuth channel); a free platform (``azimuth_free``)
      turns at ``-e_z - coupling``.  That motion rotates the tilt (stepping ``V``
      through ``k_n``) and the Earth rate in platform axes; its uncertainty over an
      interval (the trapezoid's error, the reading noise, the unseen motion over a
      gap) is process noise.

    The state-dependent terms (the rotation's effect on the state) are linearised at
    the estimate, as in an extended filter.  Every interval is propagated with
    ``F = expm(A dt)`` of its own length ``dt`` (cached per distinct interval).

    Integrity: every scalar measurement is gated by its normalised innovation
    (``innovation_gate``); the normalised innovation squared over ``monitor_window_s``
    is checked against its chi-square bound, and while it fails (``inconsistent``) the
    heading sigma is inflated by the square root of the ratio and the filter does not
    declare itself aligned; a failure that lasts ``monitor_restart_s``, a non-finite
    state or covariance, a gap longer than ``max_gap_s`` or a turn that began inside a
    gap restarts the alignment, with the reason in :attr:`events`.  The attributes
    ``x_prior``, ``y`` (innovations), ``S`` (their variances) and ``nis`` are those of
    the last sample, as filterpy exposes them.
    """

    name = 'kalman'
    _CACHE = 64                       # transitions kept (distinct intervals and rates)
    _MONITOR_CONFIDENCE = 0.999
    _MAX_REJECTED_IN_ROW = 3          # then the measurement is used whatever its innovation

    def __init__(self, p: AlignmentParams, batch: int = 1, variant: str | None = None,
                 two_position: bool = False):
        self.variant = variant or p.kalman_variant
        self.two_position = two_position
        if two_position and self.variant != 'consistent':
            raise ValueError('the two-position filter needs the consistent model')
        self.needs_index = two_position
        self.name = 'kalman_two_position' if two_position else f'kalman_{self.variant}'
        self.n = km.N_TWO_POSITION if two_position else km.N_STATE
        self.follow_loop = not p.azimuth_free
        self._loop_gain = float(azimuth_loop_gain(p.azimuth_stabilisation_tau_s, p.step_s))
        self._transitions: dict = {}
        self.Rm = km.measurement_noise(p)
        # the angle sensor's error in a position: uniform within the indexing error
        self.sensor_error_sigma = p.indexing_error_arcmin * ARCMIN / np.sqrt(3.0)
        self.window = max(2, int(round(p.monitor_window_s / p.step_s)))
        self.rejected = Counter()          # measurements rejected, by reason
        super().__init__(p, batch)

    # ------------------------------------------------------------------ model
    def _transition(self, dt: float, rate: float = 0.0):
        """``(F, Q, na)`` over ``dt`` at platform rate ``rate`` (the nominal turn's).

        ``na = kb.active_rows(F)``: the rows of ``F`` that mix states, which the compiled
        predictions multiply by (kept with ``F``, not found again every step).
        """
        key = (round(dt * 1e6), round(rate * 1e9))
        if key not in self._transitions:
            if len(self._transitions) >= self._CACHE:
                self._transitions.pop(next(iter(self._transitions)))
            # from the rounded interval: stamps in whole ns and model times in float
            # seconds give the same transition
            F, Q = km.transition(self.p, self.variant, key[1] * 1e-9, n=self.n, dt=key[0] * 1e-6)
            self._transitions[key] = (F, Q, kb.active_rows(F))
        return self._transitions[key]

    def reset(self):
        super().reset()
        self._gimbal = None
        self._w_prev = None
        self._dt_prev = None
        self._w_bound = np.zeros(self.B)      # recent bound of the loop rate [rad/s]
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

    def _prior_sd(self) -> list[float]:
        p = self.p
        drift = p.drift_prior_deg_h * DEG / 3600.0
        gm = p.random_drift_sigma_deg_h * DEG / 3600.0
        sd = [10 * p.tilt_sigma] * 2 + [10 * p.velocity_sigma] * 2 + [self.u_N] * 2 + [drift] * 2 + [gm] * 2
        if self.two_position:
            ez = max(p.azimuth_drift_deg_h, abs(p.drift_z_deg_h), 1e-6) * DEG / 3600
            sd += [p.accel_bias_prior_g] * 2 + [self.sensor_error_sigma, ez, 0.0]
        return sd

    def _init(self, tilt, velocity, runs=None):
        """Initial state from the readings (all runs, or the runs of mask ``runs``)."""
        x = np.zeros((self.B, self.n))
        x[:, km.TILT] = tilt
        x[:, km.VEL] = velocity
        P0 = np.diag(np.square(self._prior_sd()))
        if runs is None:
            self.x = x
            # the two-position filter's covariance depends on each run's state (linearised
            # rotations); the linear single-position filters share one for all runs
            shared = 1 if not self.two_position else self.B
            self.P = np.broadcast_to(P0, (shared, self.n, self.n)).copy()
            return
        if self.P.shape[0] != self.B:
            self.P = np.broadcast_to(self.P, (self.B, self.n, self.n)).copy()
        self.x[runs] = x[runs]
        self.P[runs] = P0
        self._nis_window[:, runs] = 0.0
        self._rej_window[:, runs] = 0.0
        self.inconsistent[runs] = False
        self.inflation[runs] = 1.0
        self._bad_since[runs] = np.nan

    def wants_index(self) -> bool:
        p = self.p
        return self.two_position and self._schedule_wants(p.index_time_s, p.index_count, p.index_period_s)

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
            if not self.two_position:
                moved = self._watch_motion(dt, gimbal_angle, self.command)
                if moved.any():
                    self._motion_restarted(moved)
                    self._restart(f'the platform turned more than 4 azimuth_jitter_deg '
                                  f'({4 * self.p.azimuth_jitter_deg:g} deg) under its azimuth loop',
                                  moved, sample)
                    if self.t0 is None or self.x is None:
                        return
            if step.start_unknown and self.two_position:
                self._restart('the turn began inside a gap of the input', sample=sample)
                return
            if step.lost:
                self._restart('the platform turned unseen (the gimbal reads another position)',
                              sample=sample)
                return
            self._predict(dt, step, gimbal_angle)
        self._gimbal = gimbal_angle
        self.x_prior = self.x.copy()
        z = np.concatenate([tilt, velocity], axis=1)
        # an outlier is a sample or two; a run of rejections is the model losing its way,
        # which the monitor must see (and the gate must not make worse)
        force = self._rejected_in_row >= self._MAX_REJECTED_IN_ROW
        self.x, self.P, self.y, self.S, accepted, finite = kb.update_gated(
            self.x, self.P, z, self._noise(tilt), self.p.innovation_gate, force, with_finite=True)
        rejected = ~accepted
        self._rejected_in_row = np.where(rejected, self._rejected_in_row + 1, 0)
        self.rejected['innovation'] += int(rejected.sum())
        self.nis = np.sum(np.minimum(self.y ** 2 / self.S, self.p.innovation_gate ** 2), axis=1)
        self._monitor(rejected.sum(axis=1))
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

    def _noise(self, tilt) -> np.ndarray:
        """The measurement variances of this sample, ``(m,)`` or per run ``(B, m)``.  The one-position
        filters do not model the platform's azimuth motion, which turns the tilt (and
        steps V through ``k_n``) by the swing residual: that unmodelled motion,
        ``|tilt| jitter``, is measurement noise for them."""
        if self.two_position:
            return np.diag(self.Rm)
        turn = np.hypot(tilt[:, 0], tilt[:, 1]) * self.jitter
        extra = np.stack([turn ** 2] * 2 + [(self.p.k_n_m_s * turn) ** 2] * 2, axis=1)
        return np.diag(self.Rm)[None, :] + extra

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
        if _monitor_kernel is not None:            # one loop over the runs, the arithmetic below
            bad, bad_since, inflation = np.empty(self.B, bool), np.empty(self.B), np.empty(self.B)
            _monitor_kernel(self._nis_window, self._rej_window, float(dof), bound, self.t, self.inconsistent,
                            self._bad_since, bad, bad_since, inflation)
            self.inconsistent, self._bad_since, self.inflation = bad, bad_since, inflation
            return
        ratio = self._nis_window.sum(axis=0) / dof
        rejected_share = self._rej_window.sum(axis=0) / dof
        bad = (ratio > bound) | (rejected_share > 0.05)
        self._bad_since = np.where(bad & ~self.inconsistent, self.t, self._bad_since)
        self._bad_since = np.where(bad, self._bad_since, np.nan)
        self.inconsistent = bad
        self.inflation = np.where(bad, np.sqrt(np.maximum(ratio, 1.0)
                                               / (1.0 - np.minimum(rejected_share, 0.9))),
                                  1.0)

    def _predict(self, dt: float, step: TurnStep, gimbal_angle):
        """Propagate over ``dt`` from the previous sample with the model the platform followed."""
        rate = step.rotation / dt
        F, Q, na = self._transition(dt, rate)
        if not self.two_position:
            self.x, self.P = kb.predict(self.x, self.P, F, Q, na)
            return
        if step.started:
            self._begin_turn()
        # the interval as the transition has it (whole microseconds), so that stamps in whole
        # ns and model times in float seconds, a rounding apart, propagate alike
        dt = round(dt * 1e6) * 1e-6
        # the azimuth motion over the interval besides the nominal turn (which is in F):
        # the loop's, less the azimuth drift (a state) and the tilt's coupling into the
        # azimuth channel, and during a turn the new position's sensor error, spread at
        # its constant rate.  The loop is digital (core.platform): after a reading it turns
        # the platform at a rate set by that reading, so between consecutive readings the
        # motion is the previous reading's rate times the interval, exactly.  Across a gap
        # the unseen readings' commands are interpolated (core.platform.loop_motion), and
        # their doubt is the rate's recent bound over the unseen time, with the reading
        # noise through the loop
        h = self.p.step_s
        loop2, gap = 0.0, 0.0
        if self.follow_loop:
            w0 = self._loop_rate(self._gimbal, self.command_prev)
            w1 = w0
            if dt > 1.5 * h:
                w_now = self._loop_rate(gimbal_angle, self.command)
                w1 = loop_motion(w0, w_now, dt, h, self._w_prev, self._dt_prev) / dt
                loop2 = (self.p.gimbal_noise_arcmin * ARCMIN * self._loop_gain / h * dt) ** 2 / 2
                gap = dt - h
                self._w_bound = np.maximum(self._w_bound, np.abs(w_now))
            self._w_prev, self._dt_prev = w0, dt
            self._w_bound = np.maximum(np.abs(w0), self._w_bound * np.exp(-dt / 60.0))
            w0 = wm = w1
        else:
            w0 = w1 = wm = np.zeros(self.B)
        # one compiled loop over the runs (km.two_position_predict); the numpy path is its
        # reference (equal to rounding)
        out = None
        if na <= km.N_TURN_ROWS:
            out = km.two_position_predict(self.x, self.P, F, Q, dt, step.fraction, self.p.k_n_m_s, w0, w1, wm,
                                          self._w_bound, dt ** 3 / (12 * h ** 2), loop2, gap)
        if out is None:
            out = self._predict_turn_numpy(dt, step.fraction, F, Q, w0, w1, wm, loop2, gap)
        self.x, self.P = out
        if step.ended:
            self._end_turn()
        if self.phase == 'turning' and not self.turning:
            self.phase = 'position2'

    def _predict_turn_numpy(self, dt, fraction, F, Q, w0, w1, wm, loop2, gap):
        """The two-position predict in numpy over the run axis; returns ``x, P``.

        The reference of ``km.two_position_predict`` (which documents the model).
        """
        x = self.x
        ax, ay = x[:, km.I_ALPHA_X], x[:, km.I_ALPHA_Y]
        u_xi, u_eta = x[:, km.I_U_XI], x[:, km.I_U_ETA]
        bx, by = x[:, km.I_BIAS_X], x[:, km.I_BIAS_Y]
        coupling = u_eta * (ax - bx) - u_xi * (ay - by)
        w = (w0 + w1) / 2 - x[:, km.I_EZ] - coupling
        angle = w * dt + (x[:, km.I_DELTA] - x[:, km.I_DELTA_OLD]) * fraction
        # The motion turns the tilt (stepping V through k_n) and the Earth rate alike,
        # exactly (the rotation, not its first order): the platform's azimuth is
        # integrated, so an error of the drift estimate walks the heading, and P says so
        # (nothing assumes the platform's mean azimuth is fixed).
        # Half the motion before the interval's dynamics and half after (Strang
        # splitting): the motion and the levelling do not commute, and turning at one end
        # leaves a bias of (angle x the interval's change of tilt) per interval.
        T, dT = km.rotations(angle / 2, self.p.k_n_m_s, self.n)
        FT = F @ T
        TFT = T @ FT
        DFx = 0.5 * (np.einsum('bij,bj->bi', dT @ FT, x)
                     + np.einsum('bij,bj->bi', T @ F @ dT, x))  # d x' / d angle
        # the angle's dependence on the states (linearised): the azimuth drift, the
        # coupling of tilt and Earth rate (u_eta (ax - bx) - u_xi (ay - by))
        cols = {km.I_EZ: -dt * DFx}
        for j, dc in ((km.I_U_ETA, ax - bx), (km.I_U_XI, -(ay - by)), (km.I_ALPHA_X, u_eta),
                      (km.I_BIAS_X, -u_eta), (km.I_ALPHA_Y, -u_xi), (km.I_BIAS_Y, u_xi)):
            cols[j] = cols.get(j, 0.0) - dt * dc[:, None] * DFx
        if fraction:
            cols[km.I_DELTA] = fraction * DFx
            cols[km.I_DELTA_OLD] = -fraction * DFx
        h = self.p.step_s
        doubt2 = (np.abs(w1 - 2 * w0 + wm) * dt ** 3 / (12 * h ** 2)) ** 2
        if self.follow_loop:
            doubt2 = doubt2 + loop2
            doubt2 = doubt2 + (self._w_bound * gap) ** 2
        Q = Q + doubt2[:, None, None] * DFx[:, :, None] * DFx[:, None, :]
        return kb.predict_each(x, self.P, TFT, cols, Q)

    def _begin_turn(self) -> None:
        """A turn begins: the sensor error of the position left moves to its own state.

        The platform rests at the nominal angle + ``delta_old`` and stops the turn at
        the new nominal angle + ``delta_new``: the turn is nominal + ``delta_new -
        delta_old``, spread over it at its constant rate.  ``delta_old`` keeps its
        estimate and correlations; ``delta_new`` gets a fresh prior.
        """
        x, P, i, j = self.x, self.P, km.I_DELTA, km.I_DELTA_OLD
        x[:, j] = x[:, i]
        P[:, j, :] = P[:, i, :]
        P[:, :, j] = P[:, :, i]
        x[:, i] = 0.0
        P[:, i, :] = 0.0
        P[:, :, i] = 0.0
        P[:, i, i] = self.sensor_error_sigma ** 2

    def _end_turn(self) -> None:
        """The turn is over: the old position's error is of no further use (marginalised)."""
        j = km.I_DELTA_OLD
        self.x[:, j] = 0.0
        self.P[:, j, :] = 0.0
        self.P[:, :, j] = 0.0

    def _loop_rate(self, gimbal_angle, command: float) -> np.ndarray:
        """Platform azimuth rate the digital azimuth loop commands over the step after a reading:
        ``-(gimbal - command) (1 - exp(-h / tau)) / h`` (``core.platform``)."""
        return wrap_pi(gimbal_angle - command) * (-self._loop_gain / self.p.step_s)

    def _publish_estimate(self):
        x = self.x
        u_xi, u_eta = x[:, km.I_U_XI], x[:, km.I_U_ETA]
        # the angle sensor reads the nominal angle: heading = azimuth - reading - delta; in
        # a turn the sensor's error goes from the old position's to the new one's at the
        # turn's rate, as the platform does (the reading follows the nominal ramp)
        # (numpy's arctan2 here in both paths: it is vectorised, and not libm's to the last bit)
        done = 1.0
        delta = 0.0
        if self.two_position:
            done = min(abs(self.command - self.position) / np.pi, 1.0) if self.turning else 1.0
            delta = done * x[:, km.I_DELTA] + (1.0 - done) * x[:, km.I_DELTA_OLD]
        self.platform_azimuth = np.arctan2(-u_xi, u_eta) - delta
        floor2 = (1e-3 * self.u_N) ** 2            # |u|^2 below it: no estimate yet, sigma huge
        jitter2 = (0.0 if self.two_position else self.jitter ** 2) + self.reading_var
        i_new, i_old = (km.I_DELTA, km.I_DELTA_OLD) if self.two_position else (-1, -1)
        if _publish_kernel is not None:            # one loop over the runs, the arithmetic below
            B = self.B
            self.azimuth_sigma, self.drift, self.drift_sigma = np.empty(B), np.empty((B, 2)), np.empty((B, 2))
            _publish_kernel(x, self.P, i_new, -done, i_old, -(1.0 - done), floor2, jitter2,
                            self.inflation, UNALIGNED_SIGMA, self.azimuth_sigma, self.drift, self.drift_sigma)
        else:
            r2 = np.maximum(u_xi ** 2 + u_eta ** 2, floor2)
            # var = J P J^T over the non-zero entries of the heading's gradient J (4, 5 and
            # the two sensor errors): a few (B,) products instead of a (B, n, n) contraction
            J = {km.I_U_XI: -u_eta / r2, km.I_U_ETA: u_xi / r2}
            if self.two_position:
                J[i_new] = -done
                J[i_old] = -(1.0 - done)
            P = np.broadcast_to(self.P, (self.B, self.n, self.n))
            var = 0.0
            for i, Ji in J.items():
                PJ = 0.0
                for j, Jj in J.items():
                    PJ = PJ + P[:, i, j] * Jj
                var = var + Ji * PJ
            # no Earth-rate estimate yet (u = 0 at the first sample): the heading is undefined,
            # not known to the jitter (J = 0 there would mark the filter aligned at t = 0)
            var = np.where(u_xi ** 2 + u_eta ** 2 < floor2, UNALIGNED_SIGMA ** 2, var)
            self.azimuth_sigma = np.minimum(np.sqrt(var + jitter2) * self.inflation, UNALIGNED_SIGMA)
            self.drift = x[:, km.DRIFT].copy()
            self.drift_sigma = np.sqrt(np.diagonal(P, axis1=1, axis2=2)[:, km.DRIFT]).copy()
        if self.two_position:
            # the two-position filter measures u itself: its magnitude checks the latitude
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
        if self.elapsed <= self.p.duration_s and not self.inconsistent.any():
            self._mark_aligned()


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


try:                                   # numba: the monitor and the published estimate as loops over runs
    from numba import njit as _njit
    _monitor_kernel = _njit(cache=True, nogil=True)(_monitor_kernel_py)
    _publish_kernel = _njit(cache=True, nogil=True)(_publish_kernel_py)
except ImportError:                    # pragma: no cover - numba is pinned in requirements.txt
    _monitor_kernel = _publish_kernel = None
