"""The estimators' common part: the interface, the turn tracking and the turn schedule.

Every estimator consumes the same readings one sample at a time, for ``B`` runs at once,
and exposes the azimuth of the platform y axis in its current position, its sigma and
the horizontal drift estimates (:class:`Estimator`).  ``Estimator._track_turn``
follows the 180 deg turns from the gimbal reading and rate (:class:`TurnStep`), and
``Estimator._schedule_wants`` is the turn schedule the caller commands.
"""
from __future__ import annotations

from collections import Counter
from typing import NamedTuple

import numpy as np

from ..angles import wrap_pi
from ..params import AlignmentParams
from ..platform import turn_steps
from ..units import ARCMIN, DEG, EARTH_RATE

# the gimbal turns at the slew rate; the vehicle swing moves the reading far slower
_TURN_RATE_FRACTION = 0.5
UNALIGNED_SIGMA = np.pi   # sigma reported before an estimate exists
MODEL_HEADING_SIGMA = 1e-3 * DEG   # the estimators' model fidelity in heading, whatever the noise
READING_MARGIN = 1.5               # the white gimbal reading's sigma, as published in the heading's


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
        The standard deviation of the heading it gives with the current reading
        (:meth:`heading`) [rad]: the platform azimuth's, the gimbal reading noise's, and
        at least the model's fidelity (:data:`MODEL_HEADING_SIGMA`).
    drift, drift_sigma : ndarray (B, 2)
        Horizontal systematic drift estimates and sigmas, platform axes [rad/s].
    phase : str
        ``levelling``, ``position1``, ``turning``, ``position2``, ``aligned``, ``done``
        or ``failed``.
    first_turn_seen_s, first_turn_ended_s : float or None
        Elapsed time [s] of the first sample of the first 180 deg turn, and of the
        first sample at rest after it.
    last_turn_seen_s : float or None
        Elapsed time [s] of the first sample of the latest turn (the first one's until
        another).  Every turn time is on this clock, the time since the first sample.
    turns : int
        Turns completed.
    position : float
        Nominal gimbal angle of the position the platform rests in [rad] (a multiple
        of pi, unwrapped: taken from the first reading, then moved by every turn).
    events : list of str
        What the estimator did on its own (restarts and why), oldest first; the
        caller logs and clears them.
    rejected : Counter
        Measurements the estimator's own gate rejected, by reason (none for the
        gyrocompasses).
    inconsistent : ndarray (B,) of bool
        The runs whose innovations fail their consistency test now (a Kalman filter's
        monitor; never for the gyrocompasses, whose sigma covers their model).
    """

    name = 'estimator'
    needs_index = False

    # ------------------------------------------------------------------ what a method answers
    @classmethod
    def turn_times(cls, p: AlignmentParams) -> list[float] | None:
        """When the method's schedule turns the platform [s after start]; None: it never does."""
        return None

    @classmethod
    def label(cls, p: AlignmentParams) -> str:
        """The name the estimator reports (its method's, or the Kalman model's)."""
        return cls.name

    @classmethod
    def model_variant(cls, p: AlignmentParams) -> str:
        """The Kalman model family it runs (``consistent``, ``paper``; '' for none)."""
        return ''

    @classmethod
    def follows_any_turn(cls, p: AlignmentParams) -> bool:
        """It takes a turn whenever the platform makes it (a bag's recorded turn, say), rather
        than only at the times of its own schedule."""
        return False

    def __init__(self, p: AlignmentParams, batch: int = 1):
        self.p = p
        self.B = batch
        self.u_N = EARTH_RATE * np.cos(p.latitude_deg * DEG)
        self.slew = p.slew_rate_deg_s * DEG
        self.n_turn = turn_steps(p.slew_rate_deg_s, p.step_s)
        self.turn_duration = self.n_turn * p.step_s
        # double's heading carries the mean of two positions' sensor errors, each uniform
        # within the indexing error: sigma = bound / sqrt(3) / sqrt(2)
        self.index_sigma = p.indexing_error_arcmin * ARCMIN / np.sqrt(6.0)
        self.jitter = p.azimuth_jitter_deg * DEG
        # the heading subtracts the current gimbal reading: its noise is in the heading's
        # sigma, and so is what the linearised model is good for (a noise-free platform
        # does not make the estimate exact).  The reading's error is drawn anew for every
        # message, so over the thousands a run publishes its largest reaches ~4 of its
        # sigmas: it enters at READING_MARGIN times its sigma, which keeps every message
        # of a run within 4 published sigmas (DESIGN.md section 7 counts each message)
        self.reading_var = (READING_MARGIN * p.gimbal_noise_arcmin * ARCMIN) ** 2 + MODEL_HEADING_SIGMA ** 2
        self.events: list[str] = []
        self.restarts = 0
        self.rejected: Counter = Counter()
        self.reset()

    def reset(self) -> None:
        self.t0 = None
        self.t = 0.0
        self.phase = 'levelling'
        self.index_requested = False
        self.index_requests = 0    # turns the schedule has asked for
        self.first_turn_seen_s = None    # elapsed time the first turn was seen
        self.last_turn_seen_s = None     # ... the latest turn was seen
        self._turn_began_s = None        # ... the latest turn began (the sample before it was seen)
        self.first_turn_ended_s = None   # ... of the first sample at rest after the first turn
        self._in_turn = False            # a turn is in progress (it began at _turn_began_s)
        self.turns = 0             # turns completed
        self.position = None       # nominal gimbal angle at rest [rad]
        self._turn_sign = 0.0
        self._turn_unrequested = False
        self._turn_t_last = None   # time of the previous _track_turn call
        self.command = np.nan      # nominal gimbal angle now [rad]
        self.command_prev = np.nan  # ... at the previous sample
        self.platform_azimuth = np.full(self.B, np.nan)
        self.azimuth_sigma = np.full(self.B, UNALIGNED_SIGMA)
        self.drift = np.full((self.B, 2), np.nan)
        self.drift_sigma = np.full((self.B, 2), np.inf)
        self.time_aligned = None
        self._earth_rate_reported = False
        if not isinstance(getattr(type(self), 'inconsistent', None), property):   # an estimator's own test
            self.inconsistent = np.zeros(self.B, bool)

    # ------------------------------------------------------------------ helpers
    @property
    def elapsed(self) -> float:
        return 0.0 if self.t0 is None else self.t - self.t0

    @property
    def turning(self) -> bool:
        """A turn is in progress."""
        return self._in_turn

    def wants_index(self) -> bool:
        """True once per turn, when the schedule wants a 180 deg turn; the caller commands it."""
        return False

    def _schedule_wants(self, first_s: float, count: int = 1, period_s: float = 0.0) -> bool:
        """The next of ``count`` turns is due: the first at elapsed ``first_s``, each later one
        ``period_s`` after the previous one started (so a late turn delays the ones after
        it rather than crowding them), none in progress and every earlier one made."""
        k = self.index_requests
        due = first_s if k == 0 or self._turn_began_s is None else self._turn_began_s + period_s
        if k < count and self.elapsed >= due and not self.turning and self.turns >= k:
            self.index_requests += 1
            self.index_requested = True
            return True
        return False

    def _command_at(self, t: float) -> float:
        """Nominal gimbal angle at time ``t`` (the turn in progress at its constant rate)."""
        if not self._in_turn:
            return self.position
        progress = min(max((t - self.t0 - self._turn_began_s) / self.turn_duration, 0.0), 1.0)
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
        if self.turns and self.first_turn_ended_s is None:
            self.first_turn_ended_s = self.elapsed          # the first sample at rest after the turn
        turning = np.mean(is_turning(rate, self.p.slew_rate_deg_s)) > 0.5
        started = unknown = False
        if turning and not self._in_turn:
            started = True
            t_start = t_prev
            if t - t_prev > 1.5 * self.p.step_s:
                unknown = True
                if gimbal_angle is not None:
                    done = abs(_median(wrap_pi(np.asarray(gimbal_angle) - self.position)))
                    t_start = min(max(t - done / (np.pi / self.turn_duration), t_prev), t)
            self._in_turn = True
            self._turn_sign = float(np.sign(np.mean(rate)))
            # a turn the schedule did not ask for may be the vehicle turning, which the gimbal
            # rate alone does not tell from an indexing turn (_doubt_unrequested_turn)
            self._turn_unrequested = self.index_requests <= self.turns
            if self.first_turn_seen_s is None:
                self.first_turn_seen_s = self.elapsed
            self.last_turn_seen_s = self.elapsed
            self._turn_began_s = t_start - self.t0
            self.phase = 'turning'
        c0, c1 = self._command_at(t_prev), self._command_at(t)
        ended = False
        if self._in_turn and t - self.t0 >= self._turn_began_s + self.turn_duration - 1e-9:
            self.position += self._turn_sign * np.pi
            self._in_turn = False
            self.turns += 1
            ended = True
        self.command_prev, self.command = c0, c1
        lost = (not self.turning and gimbal_angle is not None
                and abs(_median(wrap_pi(np.asarray(gimbal_angle) - c1))) > np.pi / 2)
        return TurnStep(c1 - c0, abs(c1 - c0) / np.pi, started, ended, unknown, lost)

    def _doubt_unrequested_turn(self) -> None:
        """In a turn nobody asked for, the heading is not known: it may be the vehicle turning
        (the gimbal rate is all that tells a turn), until the turn ends as a 180 deg one (or
        the gimbal reads another position: a restart)."""
        if self.turning and self._turn_unrequested:
            self.azimuth_sigma = np.full(self.B, UNALIGNED_SIGMA)

    def _mark_aligned(self) -> None:
        if self.time_aligned is None and np.all(self.azimuth_sigma < self.p.aligned_sigma_deg * DEG):
            self.time_aligned = self.elapsed
            self.phase = 'aligned'

    # |u| more than this many sigmas from u cos(latitude_deg): the settings contradict the data
    EARTH_RATE_GATE = 5.0

    def _watch_motion(self, dt: float, gimbal_angle, command: float) -> np.ndarray:
        """For the estimators that take the platform as still: the runs that have turned
        more than the jitter they allow (4 ``azimuth_jitter_deg``) since they (re)started.

        The platform's motion under its azimuth loop comes from the gimbal reading
        (:class:`core.double_fit.SwingTracker`, less its slow drift balance): an initial
        azimuth error being pulled in, a swing larger than told.  The caller starts those
        runs again (:meth:`_motion_restarted`); their estimate mixed two orientations.
        """
        from ..double_fit import SwingTracker
        if self.p.azimuth_free:
            return np.zeros(self.B, bool)
        if getattr(self, '_motion', None) is None:
            self._motion = SwingTracker(self.p.azimuth_stabilisation_tau_s, self.p.step_s, self.B)
            self._motion_ref = np.zeros(self.B)
        self._motion.update(dt, gimbal_angle, command)
        moved = np.abs(self._motion.theta - self._motion_ref)
        return moved > 4.0 * self.jitter + 5.0 * np.sqrt(self.reading_var)

    def _motion_restarted(self, runs) -> None:
        """Runs ``runs`` start again: their motion counts from now."""
        self._motion_ref = np.where(runs, self._motion.theta, self._motion_ref)

    def _check_earth_rate(self, magnitude, variance) -> np.ndarray:
        """Runs whose estimated horizontal Earth rate contradicts the latitude they were told.

        A levelled platform sees ``u cos(lat)``: once its magnitude is measured (its sigma
        below a fifth of it), a magnitude :attr:`EARTH_RATE_GATE` sigmas from the told
        latitude's says the setting is wrong, and the heading computed with it cannot be
        trusted.  The first time, :attr:`events` says so with the latitude the data imply.
        """
        m = np.asarray(magnitude, float)
        sd = np.sqrt(np.maximum(np.asarray(variance, float), 0.0) + (1e-3 * self.u_N) ** 2)
        measured = sd < 0.2 * self.u_N
        bad = measured & (np.abs(m - self.u_N) > self.EARTH_RATE_GATE * sd)
        if bad.any() and not self._earth_rate_reported:
            self._earth_rate_reported = True
            k = int(np.flatnonzero(bad)[0])
            implied = np.degrees(np.arccos(min(m[k] / EARTH_RATE, 1.0)))
            self.events.append(
                f'the Earth rate the platform sees ({m[k] / self.u_N:.3f} of u cos(latitude), as at '
                f'latitude {implied:.1f} deg) contradicts latitude_deg = {self.p.latitude_deg:g}'
                + ('' if self.B == 1 else f' ({int(bad.sum())} of {self.B} runs)')
                + ': heading published as unknown')
        return bad

    def heading(self, gimbal_angle) -> np.ndarray:
        """Vehicle heading, clockwise from north in [0, 2 pi): platform azimuth - gimbal."""
        return np.mod(self.platform_azimuth - np.asarray(gimbal_angle), 2.0 * np.pi)

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate) -> None:
        raise NotImplementedError
