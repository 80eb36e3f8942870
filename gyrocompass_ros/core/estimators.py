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

from collections import Counter
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from scipy.stats import chi2

from . import kalman_batch as kb
from . import double_fit as _df
from . import kalman_model as km
from .angles import wrap_pi
from .params import AlignmentParams
from .platform import turn_steps
from .units import ARCMIN, DEG, EARTH_RADIUS, EARTH_RATE

# the gimbal turns at the slew rate; the vehicle swing moves the reading far slower
_TURN_RATE_FRACTION = 0.5
UNALIGNED_SIGMA = np.pi   # sigma reported before an estimate exists
_LINEAR_SIGMA = 0.2       # double: a sigma [rad] past which its linearisation is not trusted


@lru_cache(maxsize=None)
def _nis_bound(confidence: float, dof: int) -> float:
    """Upper bound of a chi-square variable with ``dof`` degrees of freedom, over ``dof``."""
    return float(chi2.ppf(confidence, dof) / dof)


def _median(a) -> float:
    a = np.asarray(a, float)
    return float(a.flat[0]) if a.size == 1 else float(np.median(a))


def is_turning(gimbal_rate, slew_rate_deg_s: float) -> np.ndarray:
    """Whether the platform turned since the previous sample, from the gimbal rate.

    The 180 deg turn runs at the slew rate; the vehicle's swing moves the reading far
    slower, so half the slew rate separates the two.
    """
    return np.abs(np.asarray(gimbal_rate, float)) > _TURN_RATE_FRACTION * slew_rate_deg_s * DEG


class TurnStep(NamedTuple):
    """What the platform's indexing did over the interval since the previous sample.

    Attributes
    ----------
    rotation : float
        Nominal platform rotation over the interval [rad] (signed, clockwise > 0).
    fraction : float
        Share of a whole 180 deg turn in the interval (0 at rest).
    started, ended : bool
        A turn began (ended) in the interval.
    start_unknown : bool
        The turn began inside a gap of the input, so when it began is not known to
        better than the vehicle swing allows.
    lost : bool
        At rest, the gimbal reads more than 90 deg from the position the estimator
        follows: the platform turned unseen (a turn inside a gap).
    """
    rotation: float = 0.0
    fraction: float = 0.0
    started: bool = False
    ended: bool = False
    start_unknown: bool = False
    lost: bool = False


class Estimator:
    """Common interface: feed samples with :meth:`update`, read the estimate.

    Samples carry their own time: estimators propagate over the actual interval
    between the samples they are fed, whatever it is, never an assumed step.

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
        Elapsed time [s] of the first sample of the first 180 deg turn, and of the
        first sample at rest after it.
    last_turn_started : float or None
        Elapsed time [s] of the start of the latest turn (the first one's until another).
    turns : int
        Turns completed.
    position : float
        Nominal gimbal angle of the position the platform rests in [rad] (a multiple
        of pi, unwrapped: taken from the first reading, then moved by every turn).
    events : list of str
        What the estimator did on its own (restarts and why), oldest first; the
        caller logs and clears them.
    """

    name = 'estimator'
    needs_index = False

    def __init__(self, p: AlignmentParams, batch: int = 1):
        self.p = p
        self.B = batch
        self.u_N = EARTH_RATE * np.cos(p.latitude_deg * DEG)
        self.slew = p.slew_rate_deg_s * DEG
        self.n_turn = turn_steps(p.slew_rate_deg_s, p.step_s)
        self.turn_duration = self.n_turn * p.step_s
        self.index_sigma = p.indexing_error_arcmin * ARCMIN / 2.0 / np.sqrt(3.0)
        self.jitter = p.azimuth_jitter_deg * DEG
        self.events: list[str] = []
        self.restarts = 0
        self.reset()

    def reset(self) -> None:
        self.t0 = None
        self.t = 0.0
        self.phase = 'levelling'
        self.index_requested = False
        self.index_requests = 0    # turns the schedule has asked for
        self.turn_started = None   # elapsed time of the first turn's start
        self.last_turn_started = None   # ... of the latest turn's start
        self._last_turn_start = None    # elapsed time the latest turn began (its previous sample)
        self.turn_ended = None
        self.turns = 0             # turns completed
        self.position = None       # nominal gimbal angle at rest [rad]
        self._turn_t0 = None       # time the turn in progress began [s]
        self._turn_sign = 0.0
        self._turn_t_last = None   # time of the previous _track_turn call
        self.command = np.nan      # nominal gimbal angle now [rad]
        self.command_prev = np.nan  # ... at the previous sample
        self.platform_azimuth = np.full(self.B, np.nan)
        self.azimuth_sigma = np.full(self.B, UNALIGNED_SIGMA)
        self.drift = np.full((self.B, 2), np.nan)
        self.drift_sigma = np.full((self.B, 2), np.inf)
        self.time_aligned = None

    # ------------------------------------------------------------------ helpers
    @property
    def elapsed(self) -> float:
        return 0.0 if self.t0 is None else self.t - self.t0

    @property
    def turning(self) -> bool:
        """A turn is in progress."""
        return self._turn_t0 is not None

    def wants_index(self) -> bool:
        """True once per turn, when the schedule wants a 180 deg turn; the caller commands it."""
        return False

    def _schedule_wants(self, first_s: float, count: int = 1, period_s: float = 0.0) -> bool:
        """The next of ``count`` turns is due: the first at elapsed ``first_s``, each later one
        ``period_s`` after the previous one started (so a late turn delays the ones after
        it rather than crowding them), none in progress and every earlier one made."""
        k = self.index_requests
        due = first_s if k == 0 or self._last_turn_start is None else self._last_turn_start + period_s
        if k < count and self.elapsed >= due and not self.turning and self.turns >= k:
            self.index_requests += 1
            self.index_requested = True
            return True
        return False

    def _command_at(self, t: float) -> float:
        """Nominal gimbal angle at time ``t`` (the turn in progress at its constant rate)."""
        if self._turn_t0 is None:
            return self.position
        progress = min(max((t - self._turn_t0) / self.turn_duration, 0.0), 1.0)
        return self.position + self._turn_sign * np.pi * progress

    def _track_turn(self, gimbal_rate, gimbal_angle=None) -> TurnStep:
        """Follow the platform's 180 deg turns from the gimbal; what happened since the last call.

        A sample's gimbal rate is that of the step ending at it, so a rate above half
        the slew rate says the platform turned since the previous sample.  The turn is
        modelled as the nominal 180 deg at a constant rate over ``turn_steps`` steps,
        beginning at the previous sample (the platform turns on a step boundary); the
        servo's own error, up to the indexing error, is the Kalman filter's business.
        If the previous sample is a gap away, when the turn began is estimated from the
        gimbal angle, and ``start_unknown`` says so.  Runs of a batch share the
        schedule; they may differ by the servo error at the very end of a turn, so the
        majority decides.  The position at rest is the multiple of 180 deg nearest the
        first gimbal reading, so an alignment may start in either position.
        """
        t, t_prev = self.t, self._turn_t_last
        self._turn_t_last = t
        rate = np.asarray(gimbal_rate, float)
        if self.position is None:
            angle = 0.0 if gimbal_angle is None else _median(gimbal_angle)
            self.position = float(np.round(angle / np.pi) * np.pi)
            self.command = self.command_prev = self.position
        if t_prev is None:
            return TurnStep()
        if self.turns and self.turn_ended is None:
            self.turn_ended = self.elapsed          # the first sample at rest after the turn
        turning = np.mean(is_turning(rate, self.p.slew_rate_deg_s)) > 0.5
        started = unknown = False
        if turning and self._turn_t0 is None:
            started = True
            t_start = t_prev
            if t - t_prev > 1.5 * self.p.step_s:
                unknown = True
                if gimbal_angle is not None:
                    done = abs(_median(wrap_pi(np.asarray(gimbal_angle) - self.position)))
                    t_start = min(max(t - done / (np.pi / self.turn_duration), t_prev), t)
            self._turn_t0 = t_start
            self._turn_sign = float(np.sign(np.mean(rate)))
            if self.turn_started is None:
                self.turn_started = self.elapsed
            self.last_turn_started = self.elapsed
            self._last_turn_start = t_start - self.t0
            self.phase = 'turning'
        c0, c1 = self._command_at(t_prev), self._command_at(t)
        ended = False
        if self._turn_t0 is not None and t >= self._turn_t0 + self.turn_duration - 1e-9:
            self.position += self._turn_sign * np.pi
            self._turn_t0 = None
            self.turns += 1
            ended = True
        self.command_prev, self.command = c0, c1
        lost = (not self.turning and gimbal_angle is not None
                and abs(_median(wrap_pi(np.asarray(gimbal_angle) - c1))) > np.pi / 2)
        return TurnStep(c1 - c0, abs(c1 - c0) / np.pi, started, ended, unknown, lost)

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
    residual (what the compensation leaves, or all of it for ``window``; none on a free
    platform, ``azimuth_free``, which sees none of the swing), the azimuth
    drift (bounded by ``e_z tau`` under the azimuth loop; on a free platform ``e_z``
    times the time since the positions' centres, for ``fit`` with the heading carried
    to now by the fit's own ``e_z`` and that estimate's error in the variance) and, for
    ``window``, the transient the fits say is left in the windows.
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
        self.swing = self._swing_tracker()
        self._t_prev = None
        self._chi1 = None
        self._v1_transient = None
        self._span1 = None
        self.terms = {}

    def wants_index(self) -> bool:
        return self._schedule_wants(self.p.position1_time_s)

    def _swing_tracker(self) -> _df.SwingTracker:
        """A tracker of the platform's swing residual (none on a free platform: tau 0)."""
        return _df.SwingTracker(0.0 if self.p.azimuth_free else self.p.azimuth_stabilisation_tau_s, self.B)

    def _fail(self, why: str) -> None:
        self.phase = 'failed'
        self.failure = why
        self.platform_azimuth = np.full(self.B, np.nan)
        self.azimuth_sigma = np.full(self.B, UNALIGNED_SIGMA)

    def _window_ok(self, n: int, which: str) -> bool:
        expected = self.p.window_s / self.p.step_s
        if n < 0.5 * expected:
            self._fail(f'window {which} holds {n} samples of the {expected:.0f} '
                       f'its {self.p.window_s:g} s should')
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
        self._track_turn(gimbal_rate, gimbal_angle)
        P, W = self.p.position2_time_s, self.p.window_s
        e = self.elapsed
        if self.phase == 'failed' or (self.phase == 'done' and self.mode == 'window'):
            return
        if self.turn_started is None:                # position 1
            turn = self.swing.update(dt, gimbal_angle, self.position)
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
        command = self.position                     # the nominal angle of position 2
        if was_turning or self.fit2 is None:         # the first sample after the turn
            self.swing = self._swing_tracker()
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
    def _age(self) -> float:
        """Time since the centre of what the estimate averages (the two windows, or the two fits) [s]."""
        if self.mode == 'window':
            half = self.p.window_s / 2
            centre = 0.5 * ((self.turn_started - half) + (self.turn_ended + self.p.position2_time_s - half))
        else:
            centre = 0.5 * (self.turn_started / 2 + (self.turn_ended + self.elapsed) / 2)
        return max(self.elapsed - centre, 0.0)

    def _azimuth_drift_sigma(self) -> float:
        """The azimuth drift's effect: under the loop at most ``e_z tau``; free, ``e_z`` times the age."""
        ez = self.p.azimuth_drift_deg_h * DEG / 3600.0
        if not self.p.azimuth_free:
            return ez * self.p.azimuth_stabilisation_tau_s
        return ez * self._age()

    def _solve(self):
        R = EARTH_RADIUS
        f1, f2, Cd = self.fit2.forcings()
        chi_fit, var_fit = _df.heading_from_forcing(f1, f2, Cd)
        fsum, Cs = self.fit2.forcing_sum()
        index = self.index_sigma
        azd = self._azimuth_drift_sigma()
        azd_var = azd ** 2                   # what the azimuth drift adds to the variance
        # a free platform sees none of the vehicle swing: no residual to compensate or leak
        tau_loop = not self.p.azimuth_free
        if self.mode == 'fit':
            chi1, var = chi_fit, var_fit
            swing = self.swing.leakage() if tau_loop else np.zeros(self.B)
            now = self.swing.residual if tau_loop else 0.0
            drift, dvar = fsum, np.diagonal(Cs, axis1=-2, axis2=-1)
            self.terms = {'fit': np.sqrt(var_fit)}
            if not tau_loop:
                # a free platform has turned at e_z since the fits' centre: by the fit's own
                # e_z, whose error (jointly with the forcings') is in the heading's variance
                age = self._age()
                ez, J, C = self.fit2.heading_drift_cov(f1, f2)
                now = -age * ez
                J[:, 2] = -age
                var = np.einsum('bi,bij,bj->b', J, C, J)
                azd, azd_var = age * np.sqrt(C[:, 2, 2]), 0.0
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
                                   np.sum(db ** 2, axis=1)
                                   / np.maximum(np.sum((v1 - v2) ** 2, axis=1), 1e-30))
            sem = np.hypot(self.w1.sem, self.w2.sem)
            noise = np.sqrt(np.sum((Jv * sem) ** 2, axis=1))
            var = transient ** 2 + var_fit + noise ** 2
            swing = np.sqrt(self.swing.mean_square) if tau_loop else np.zeros(self.B)
            now = 0.0
            drift = np.stack([(v1[:, 1] + v2[:, 1]) / (2 * R), -(v1[:, 0] + v2[:, 0]) / (2 * R)], axis=1)
            left = self._v1_transient + b2            # the transient left in the two windows
            dvar = (np.diagonal(Cs, axis1=-2, axis2=-1)
                    + (np.stack([left[:, 1], left[:, 0]], axis=1) / (2 * R)) ** 2)
            self.terms = {'transient': transient, 'fit': np.sqrt(var_fit), 'noise': noise}
        self.terms.update(index=np.full(self.B, index), swing=swing,
                          azimuth_drift=np.broadcast_to(azd, (self.B,)).copy())
        self.platform_azimuth = wrap_pi(chi1 + np.pi + now)          # now in position 2
        self.drift = drift
        sigma = np.sqrt(var + index ** 2 + swing ** 2 + azd_var)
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
        # the loop's (trapezoid of its rate at the two readings, from the gimbal), less
        # the azimuth drift (a state) and the tilt's coupling into the azimuth channel,
        # and during a turn the new position's sensor error, spread at its constant rate
        if self.follow_loop:
            w0 = self._loop_rate(self._gimbal, self.command_prev)
            w1 = self._loop_rate(gimbal_angle, self.command)
            wm = w0 if self._w_prev is None else self._w_prev
            self._w_prev = w0
            self._w_bound = np.maximum(np.maximum(np.abs(w0), np.abs(w1)), self._w_bound * np.exp(-dt / 60.0))
        else:
            w0 = w1 = wm = np.zeros(self.B)
        # what the trapezoid does not see: its error dt^3 w'' / 12 (w'' from the rate's
        # second difference), the reading noise through 1/tau, and over a gap the motion
        # between the readings (up to the recent bound of the rate)
        h = self.p.step_s
        loop2, gap = 0.0, 0.0
        if self.follow_loop:
            tau = self.p.azimuth_stabilisation_tau_s
            loop2 = (self.p.gimbal_noise_arcmin * ARCMIN / tau * dt) ** 2 / 2
            gap = max(dt - 1.5 * h, 0.0)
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
            doubt2 = doubt2 + (self._w_bound * gap) ** 2 / 3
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
        """Platform azimuth rate the azimuth loop commands: -(gimbal - command) / tau."""
        return wrap_pi(gimbal_angle - command) / -self.p.azimuth_stabilisation_tau_s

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
        jitter = 0.0 if self.two_position else self.jitter
        i_new, i_old = (km.I_DELTA, km.I_DELTA_OLD) if self.two_position else (-1, -1)
        if _publish_kernel is not None:            # one loop over the runs, the arithmetic below
            B = self.B
            self.azimuth_sigma, self.drift, self.drift_sigma = np.empty(B), np.empty((B, 2)), np.empty((B, 2))
            _publish_kernel(x, self.P, i_new, -done, i_old, -(1.0 - done), floor2, jitter ** 2,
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
            self.azimuth_sigma = np.minimum(np.sqrt(var + jitter ** 2) * self.inflation, UNALIGNED_SIGMA)
            self.drift = x[:, km.DRIFT].copy()
            self.drift_sigma = np.sqrt(np.diagonal(P, axis1=1, axis2=2)[:, km.DRIFT]).copy()
        if self.elapsed <= self.p.duration_s and not self.inconsistent.any():
            self._mark_aligned()


def _monitor_kernel_py(nis_window, rej_window, dof, bound, t, inconsistent, bad_since, bad, bad_since_out,
                       inflation):
    """``KalmanEstimator._monitor``'s test, run by run, into ``bad``, ``bad_since_out``, ``inflation`` (B,).

    The windows (W, B) are summed over the rows in order, as numpy sums axis 0 of a
    C-ordered array (equal bit for bit); ``np.maximum``/``np.minimum`` keep a NaN.
    """
    W, B = nis_window.shape
    for b in range(B):
        s_nis = 0.0
        s_rej = 0.0
        for k in range(W):
            s_nis += nis_window[k, b]
            s_rej += rej_window[k, b]
        ratio = s_nis / dof
        share = s_rej / dof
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
