"""Azimuth estimators, batched along a leading run axis.

All estimators consume the same readings (accelerometer angles, integrator outputs,
gimbal angle and rate) one sample at a time, for ``B`` runs at once, and expose the
estimated azimuth of the platform y axis in its *current* position, its sigma and the
horizontal drift estimates.  The vehicle heading follows from the gimbal reading:
``heading = platform_azimuth - gimbal_angle`` (:meth:`Estimator.heading`).

* :class:`SingleGyrocompass` -- ``chi = atan2(Vy, Vx)``, for comparison; biased by
  the east drift (``~ e_E / (u cos lat)``).
* :class:`DoubleGyrocompass` -- the paper's two-position method: a position, a 180 deg
  turn, a second position, then ``chi = atan2(Vy1 - Vy2, Vx1 - Vx2)`` from each
  position's steady integrator output and the drifts from the half-sums, with the
  channel assignment that follows from eq. 1: ``ebar_x = (Vy1 + Vy2) / 2R``,
  ``ebar_y = -(Vx1 + Vx2) / 2R`` (the paper swaps them).  The steady output is fitted
  with the levelling loop's known response (``core.double_fit``, default) or, as in the
  paper, averaged over a window.  The azimuth drift needs no compensation: the platform
  is held to the vehicle by the angle sensor (see ``core.platform``), which bounds its
  effect to ``ez tau``; the limits are half the indexing error and the random drift.
* :class:`KalmanEstimator` -- the 10-state filter of eq. 2 (``core.kalman_model``),
  variant ``consistent`` or ``paper``; with ``two_position=True`` it runs through a
  180 deg turn with the turn in the model, which makes every state observable.

The Kalman filters use ``core.kalman_batch`` (filterpy's predict/update equations
over a run axis); run ``i`` of a batch is the single run with the same readings.
"""
from __future__ import annotations

import numpy as np
from . import kalman_batch as kb
from . import double_fit as _df
from . import kalman_model as km
from .params import ARCMIN, DEG, EARTH_RADIUS, EARTH_RATE, AlignmentParams
from .platform import turn_steps, wrap_pi  # noqa: F401  (wrap_pi: re-exported)

# the gimbal turns at the slew rate; the vehicle swing moves the reading far slower
_TURN_RATE_FRACTION = 0.5
UNALIGNED_SIGMA = np.pi   # sigma reported before an estimate exists
_LOOP_MEAN_S = 100.0      # two-position: the azimuth loop's mean rate is taken over this
_LINEAR_SIGMA = 0.2       # double: a sigma [rad] past which its linearisation is not trusted


def is_turning(gimbal_rate, slew_rate_deg_s: float) -> np.ndarray:
    """Whether the platform turned since the previous sample, from the gimbal rate.

    The 180 deg turn runs at the slew rate; the vehicle's swing moves the reading far
    slower, so half the slew rate separates the two.
    """
    return np.abs(np.asarray(gimbal_rate, float)) > _TURN_RATE_FRACTION * slew_rate_deg_s * DEG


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
        ``levelling``, ``position1``, ``turning``, ``position2``, ``aligned``, ``done``
        or ``failed``.
    turn_started, turn_ended : float or None
        Elapsed time [s] at which the 180 deg turn was first and last seen.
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
        turning = np.mean(is_turning(rate, self.p.slew_rate_deg_s)) > 0.5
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
    """Running mean of V over a time window, per run, with its standard error."""

    def __init__(self, batch):
        self.n = 0
        self.v = np.zeros((batch, 2))
        self.v2 = np.zeros((batch, 2))

    def add(self, t, velocity):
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
    """Two-position (double) analytic gyrocompassing of the paper, batched.

    Position 1 lasts until the turn starts, whenever it starts; position 2 answers
    ``position2_time_s`` after the turn ends.  Each position's steady integrator output
    comes from ``p.double_estimate``:

    * ``fit`` (default): the levelling loop's known response fitted to all of the
      position's readings, swing compensated (:mod:`core.double_fit`); after the first
      answer the position-2 fit goes on refining it.  The heading refers to the
      platform's azimuth now (its swing residual from the gimbal reading).
    * ``window``: the paper's mean of ``V`` over the last ``window_s`` of each position.

    Windows are defined by time (the stamps), not by sample counts.  A turn too early
    to fill the first window, or a window holding fewer than half the samples its span
    should, gives no heading (phase ``failed``, ``failure`` says why), not a wrong one.

    The sigma is built from the physics, term by term (:meth:`sigma_terms`): the fit's
    covariance (reading noise, the Gauss-Markov drift and its change between the
    positions, the transient's uncertainty), half the indexing error (uniform), the swing
    residual (what the compensation leaves, or all of it for ``window``), the azimuth
    drift (bounded by ``e_z tau`` under the azimuth loop, ``e_z`` times the time since
    the positions' centres without it) and, for ``window``, the transient the fits say is
    left in the windows.
    """

    name = 'double'
    needs_index = True

    def reset(self):
        super().reset()
        self._recent = []              # (elapsed, V) of position 1, the last window's worth
        self.w1 = None
        self.w2 = _WindowMean(self.B)
        self.mode = self.p.double_estimate
        self.failure = ''
        self.fit1 = _df.PositionFit(self.p, self.B)
        self.fit2 = None
        self.swing = _df.SwingTracker(self.p.azimuth_stabilisation_tau_s, self.B)
        self._t_prev = None
        self._chi1 = None
        self._v1_transient = None
        self._span1 = None
        self.terms = {}

    def wants_index(self) -> bool:
        if not self.index_requested and self.elapsed >= self.p.position1_time_s:
            self.index_requested = True
            return True
        return False

    def _fail(self, why: str) -> None:
        self.phase = 'failed'
        self.failure = why
        self.platform_azimuth = np.full(self.B, np.nan)
        self.azimuth_sigma = np.full(self.B, UNALIGNED_SIGMA)

    def _window_ok(self, n: int, which: str) -> bool:
        expected = self.p.window_s / self.p.step_s
        if n < 0.5 * expected:
            self._fail(f'window {which} holds {n} samples of the {expected:.0f} its {self.p.window_s:g} s should')
            return False
        return True

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        self.t0 = t if self.t0 is None else self.t0
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        self.t = t
        velocity = np.asarray(velocity, float)
        tilt = np.asarray(tilt, float)
        was_turning = self.turn_started is not None and self.turn_ended is None
        self._track_turn(gimbal_rate)
        P, W = self.p.position2_time_s, self.p.window_s
        e = self.elapsed
        if self.phase == 'failed' or (self.phase == 'done' and self.mode == 'window'):
            return
        if self.turn_started is None:                # position 1
            turn = self.swing.update(dt, gimbal_angle, 0.0)
            self.fit1.update(t, tilt, velocity, turn)
            self._recent.append((e, velocity))
            while self._recent and self._recent[0][0] <= e - W + 1e-9:
                self._recent.pop(0)
            self._span1 = (0.0, e)
            self.phase = 'position1'
            return
        if self.w1 is None:                         # the turn began: freeze position 1
            self.w1 = _WindowMean(self.B)
            for te, v in self._recent:
                self.w1.add(te, v)
            if self._span1 is None or self._span1[1] < W - self.p.step_s / 2:
                self._fail(f'the turn at {e:.1f} s came before position 1 filled its {W:g} s window')
                return
            if not self._window_ok(self.w1.n, '1'):
                return
            self._v1_transient = self.w1.mean - self.fit1.steady_velocity()
        if self.turn_ended is None:
            return
        command = self.turn_sign * np.pi
        if was_turning or self.fit2 is None:         # the first sample after the turn
            self.swing = _df.SwingTracker(self.p.azimuth_stabilisation_tau_s, self.B)
            self.fit2 = _df.PositionFit(self.p, self.B, previous=self.fit1)
            self.swing.update(0.0, gimbal_angle, command)
            self.fit2.update(t, tilt, velocity, None)
        else:
            turn = self.swing.update(dt, gimbal_angle, command)
            self.fit2.update(t, tilt, velocity, turn)
        e2 = e - self.turn_ended
        if self.phase == 'turning':
            self.phase = 'position2'
        if P - W <= e2 < P:
            self.w2.add(e, velocity)
        elif e2 >= P:
            if self.phase == 'position2':
                if not self._window_ok(self.w2.n, '2'):
                    return
                self._solve()
            elif self.mode == 'fit':
                self._solve()                       # the position-2 fit goes on refining

    # ------------------------------------------------------------------ the answer
    def _azimuth_drift_sigma(self) -> float:
        """The azimuth drift's effect: under the loop at most ``e_z tau``; free, ``e_z`` times the age."""
        ez = self.p.azimuth_drift_deg_h * DEG / 3600.0
        tau = self.p.azimuth_stabilisation_tau_s
        if tau > 0:
            return ez * tau
        if self.mode == 'window':
            half = self.p.window_s / 2
            centre = 0.5 * ((self.turn_started - half) + (self.turn_ended + self.p.position2_time_s - half))
        else:
            centre = 0.5 * (self.turn_started / 2 + (self.turn_ended + self.elapsed) / 2)
        return ez * max(self.elapsed - centre, 0.0)

    def _solve(self):
        R = EARTH_RADIUS
        f1, f2, Cd = self.fit2.forcings()
        chi_fit, var_fit = _df.heading_from_forcing(f1, f2, Cd)
        fsum, Cs = self.fit2.forcing_sum()
        index = self.index_sigma
        azd = self._azimuth_drift_sigma()
        tau_loop = self.p.azimuth_stabilisation_tau_s > 0
        if self.mode == 'fit':
            chi1, var = chi_fit, var_fit
            swing = self.swing.leakage() if tau_loop else np.full(self.B, self.jitter)
            now = self.swing.residual if tau_loop else 0.0
            drift, dvar = fsum, np.diag(Cs)
            self.terms = {'fit': np.sqrt(var_fit)}
        else:
            v1, v2 = self.w1.mean, self.w2.mean
            chi1 = np.arctan2(v1[:, 1] - v2[:, 1], v1[:, 0] - v2[:, 0])
            # the transient the fits say is left in the windows, and the fits' own doubt
            b2 = v2 - self.fit2.steady_velocity()
            self._v1_transient = v1 - self.fit2.steady_velocity(f1)     # f1 refined across the turn
            Jv = _df.velocity_heading_jacobian(v1, v2)
            db = self._v1_transient - b2
            # the part along 2u moves the heading too once it is large (atan2 is not linear)
            transient = np.maximum(np.abs(np.sum(Jv * db, axis=1)),
                                   np.sum(db ** 2, axis=1) / np.maximum(np.sum((v1 - v2) ** 2, axis=1), 1e-30))
            sem = np.hypot(self.w1.sem, self.w2.sem)
            noise = np.sqrt(np.sum((Jv * sem) ** 2, axis=1))
            var = transient ** 2 + var_fit + noise ** 2
            swing = np.sqrt(self.swing.mean_square) if tau_loop else np.full(self.B, self.jitter)
            now = 0.0
            drift = np.stack([(v1[:, 1] + v2[:, 1]) / (2 * R), -(v1[:, 0] + v2[:, 0]) / (2 * R)], axis=1)
            dvar = np.diag(Cs) + (np.stack([self._v1_transient[:, 1] + b2[:, 1],
                                                      self._v1_transient[:, 0] + b2[:, 0]], axis=1) / (2 * R)) ** 2
            self.terms = {'transient': transient, 'fit': np.sqrt(var_fit), 'noise': noise}
        self.terms.update(index=np.full(self.B, index), swing=swing, azimuth_drift=np.full(self.B, azd))
        self.platform_azimuth = wrap_pi(chi1 + np.pi + now)          # now in position 2
        self.drift = drift
        sigma = np.sqrt(var + index ** 2 + swing ** 2 + azd ** 2)
        # the linearised sigma holds only while the doubt is small beside 2u: past a fifth
        # of it (a window still full of transient, a fit not yet converged) the heading is
        # published as unknown rather than with a confident sigma
        self.azimuth_sigma = np.where(np.isfinite(sigma) & (sigma < _LINEAR_SIGMA), sigma, UNALIGNED_SIGMA)
        self.drift_sigma = np.sqrt(np.broadcast_to(dvar, (self.B, 2)))
        self._mark_aligned()
        self.phase = 'done'

    def sigma_terms(self) -> dict:
        """The heading sigma's terms [rad], (B,) each, as of the last answer."""
        return dict(self.terms)


class KalmanEstimator(Estimator):
    """The Kalman estimator of eq. 2, single- or two-position, one covariance per run.

    Parameters
    ----------
    p : AlignmentParams
    batch : int
    variant : {'consistent', 'paper'}
    two_position : bool
        Run through a 180 deg turn at ``index_time_s`` (consistent model only).

    Notes
    -----
    The single-position filters have the 10 states of eq. 2.  The two-position filter
    adds four, each because the turn makes it matter:

    * the accelerometer biases ``b``: a turn rotates the tilt but not the body-fixed
      bias, so without them the ``2 b`` step at a 180 deg turn is unexplained (~1 deg);
    * the servo error ``delta`` of the turn (prior: uniform within the indexing error):
      the platform stops at ``180 deg + delta`` while the angle sensor reads 180 deg;
      it enters as an uncertain extra rotation at the end of the turn, and the heading
      subtracts it from the reading;
    * the azimuth drift ``e_z``: the platform follows the azimuth loop, which turns it at
      ``-(reading - command) / tau - e_z - coupling`` (the residual of the vehicle
      swing, seen in the gimbal reading, less the drift the loop balances and the
      tilt's coupling into the azimuth channel).  With the paper's 2 deg tilt that
      small motion rotates the tilt enough to matter.  For the Earth-rate states the
      motion is high-passed over ``_LOOP_MEAN_S``: the loop holds the platform's mean
      azimuth, and an error in the drift estimate would otherwise walk the heading.

    The state-dependent terms (the rotation's effect on the state) are linearised at
    the estimate, as in an extended filter.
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
        self.n = km.N_TWO_POSITION if two_position else km.N_STATE
        self.F, self.Q = km.transition(p, self.variant, n=self.n)
        if two_position:
            rate = np.pi / (turn_steps(p.slew_rate_deg_s, p.step_s) * p.step_s)
            self.F_turn = {s: km.transition(p, 'consistent', s * rate, n=self.n) for s in (-1, 1)}
            D = km.rotation_derivative(p.k_n_m_s, self.n)
            self.DF_turn = {s: D @ F for s, (F, _) in self.F_turn.items()}
            Du = np.zeros_like(D)                   # the Earth-rate part of a rotation ...
            Du[4:6, 4:6] = D[4:6, 4:6]
            Dt = D - Du                             # ... and the tilt part (with V)
            self.DT, self.DU = Dt @ self.F, Du @ self.F
            self.DT_turn = {s: Dt @ F for s, (F, _) in self.F_turn.items()}
            self.DU_turn = {s: Du @ F for s, (F, _) in self.F_turn.items()}
            self.follow_loop = p.azimuth_stabilisation_tau_s > 0
        self.Rm = km.measurement_noise(p)
        super().__init__(p, batch)

    def reset(self):
        super().reset()
        self._command = 0.0
        self._gimbal = None
        self._w_prev = None
        self._w_slow = np.zeros(self.B)
        self.x = None      # (B, n) states
        self.P = None      # (B, n, n) covariances

    def _init(self, tilt, velocity):
        p = self.p
        drift = p.drift_prior_deg_h * DEG / 3600.0
        gm = p.random_drift_sigma_deg_h * DEG / 3600.0
        sd = [10 * p.tilt_sigma_rad] * 2 + [10 * p.velocity_sigma_m_s] * 2 + [self.u_N] * 2 + [drift] * 2 + [gm] * 2
        if self.two_position:
            sd += [p.accel_bias_prior_g] * 2 + [2 * self.index_sigma, max(p.azimuth_drift_deg_h, 1e-6) * DEG / 3600]
        self.x = np.zeros((self.B, self.n))
        self.x[:, 0:2] = tilt
        self.x[:, 2:4] = velocity
        # the two-position filter's covariance depends on each run's state (linearised
        # rotations); the linear single-position filters share one for all runs
        runs = self.B if self.two_position else 1
        self.P = np.broadcast_to(np.diag(np.square(sd)), (runs, self.n, self.n)).copy()

    def wants_index(self) -> bool:
        if self.two_position and not self.index_requested and self.elapsed >= self.p.index_time_s:
            self.index_requested = True
            return True
        return False

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        tilt = np.asarray(tilt, float)
        velocity = np.asarray(velocity, float)
        gimbal_angle = np.asarray(gimbal_angle, float)
        if self.t0 is None:
            self.t0 = self.t = t
            self._init(tilt, velocity)
            self.phase = 'position1'
        else:
            self.t = t
            self._predict(gimbal_angle, gimbal_rate)
        self._gimbal = gimbal_angle
        z = np.concatenate([tilt, velocity], axis=1)
        self.x, self.P = kb.update_direct(self.x, self.P, z, self.Rm)
        self._publish_estimate()

    def _predict(self, gimbal_angle, gimbal_rate):
        """Propagate from the previous sample with the model the platform followed."""
        if not self.two_position:
            self.x, self.P = kb.predict(self.x, self.P, self.F, self.Q)
            return
        rate = self._track_turn(gimbal_rate)
        F, Q = self.F_turn[int(np.sign(rate))] if rate else (self.F, self.Q)
        command = self.turn_sign * self.turn_angle            # nominal gimbal angle now
        x = self.x
        sign = int(np.sign(rate))
        terms, cols = [], {}
        if rate:
            # the servo's error: the turn is 180 deg + delta at a constant rate
            DF = self.DF_turn[sign]
            DFx = x @ DF.T                                           # d x' / d angle
            terms.append((DF, x[:, km.I_DELTA] / self.n_turn))
            cols[km.I_DELTA] = DFx / self.n_turn
        if self.follow_loop:
            # the azimuth loop's motion over the step: trapezoid of its rate at the two
            # readings, less the azimuth drift it balances (a state) and the tilt's
            # coupling into the azimuth channel.  It turns the tilt (and steps V through
            # k_n) and the Earth rate in platform axes.  For the Earth rate it is
            # high-passed: the loop holds the platform's mean azimuth, so an error in the
            # drift estimate must not walk the heading.
            DT, DU = (self.DT_turn[sign], self.DU_turn[sign]) if rate else (self.DT, self.DU)
            DTx = x @ DT.T
            w0 = self._loop_rate(self._gimbal, self._command)
            w1 = self._loop_rate(gimbal_angle, command)
            wm = w0 if self._w_prev is None else self._w_prev
            self._w_prev = w0
            h = self.p.step_s
            coupling = x[:, 5] * (x[:, 0] - x[:, 10]) - x[:, 4] * (x[:, 1] - x[:, 11])
            w = (w0 + w1) / 2 - x[:, km.I_EZ] - coupling
            self._w_slow = self._w_slow + (w - self._w_slow) * h / _LOOP_MEAN_S
            terms.append((DT, w * h))
            terms.append((DU, (w - self._w_slow) * h))
            cols[km.I_EZ] = -h * DTx
            # the trapezoid's error, h^3 w'' / 12, from the rate's second difference
            doubt = (np.abs(w1 - 2 * w0 + wm) * h / 12)[:, None, None]
            DFx = x @ (DT + DU).T
            Q = Q + doubt ** 2 * DFx[:, :, None] * DFx[:, None, :]
        self.x, self.P = kb.predict_perturbed(x, self.P, F, terms, cols, Q)
        self._command = command
        if self.phase == 'turning' and self.turn_ended is not None:
            self.phase = 'position2'

    def _loop_rate(self, gimbal_angle, command: float) -> np.ndarray:
        """Platform azimuth rate the azimuth loop commands: -(gimbal - command) / tau."""
        return wrap_pi(gimbal_angle - command) / -self.p.azimuth_stabilisation_tau_s

    def _publish_estimate(self):
        x = self.x
        u_xi, u_eta = x[:, 4], x[:, 5]
        # the angle sensor reads the nominal turn: heading = azimuth - reading - delta
        delta = x[:, km.I_DELTA] if self.two_position else 0.0
        self.platform_azimuth = np.arctan2(-u_xi, u_eta) - delta
        r2 = np.maximum(u_xi ** 2 + u_eta ** 2, (1e-3 * self.u_N) ** 2)   # no estimate yet: sigma huge
        J = np.zeros((self.B, self.n))
        J[:, 4] = -u_eta / r2
        J[:, 5] = u_xi / r2
        if self.two_position:
            J[:, km.I_DELTA] = -1.0
        var = np.einsum('bi,bij,bj->b', J, np.broadcast_to(self.P, (self.B, self.n, self.n)), J)
        # no Earth-rate estimate yet (u = 0 at the first sample): the heading is undefined,
        # not known to the jitter (J = 0 there would mark the filter aligned at t = 0)
        var = np.where(u_xi ** 2 + u_eta ** 2 < (1e-3 * self.u_N) ** 2, UNALIGNED_SIGMA ** 2, var)
        jitter = 0.0 if self.two_position and self.follow_loop else self.jitter
        self.azimuth_sigma = np.sqrt(var + jitter ** 2)
        self.drift = x[:, 6:8].copy()
        self.drift_sigma = np.broadcast_to(np.sqrt(np.diagonal(self.P, axis1=1, axis2=2)[:, 6:8]), (self.B, 2)).copy()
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
