"""The Kalman filters' models: what a filter variant is, apart from the filter's cycle.

A model owns its state (size and names), its prior, its transition over an interval
and its process noise, the measurement noise it assumes, how it propagates a sample
interval (the predict), and how the heading and its gradient follow from its state.
:class:`~gyrocompass_ros.core.estimators.kalman.KalmanEstimator` keeps only the
cycle: predict, gate, monitor, publish.

* :class:`StationaryModel` -- eq. 2 as derived (``consistent``): the platform still,
  10 states; its azimuth motion under the hold loop is measurement noise;
* :class:`PaperModel` -- eq. 2 as printed (``paper``), 10 states;
* :class:`~gyrocompass_ros.core.estimators.kalman_turning.TurningModel` -- through 180 deg
  turns (two- and multi-position), 15 states, the platform's azimuth motion in the model.

A new model is a subclass in a file of its own, and a line in ``MODELS``
(``core/estimators/__init__.py``).  The state layout and the continuous-time matrices
are ``core.kalman_model``'s.
"""
from __future__ import annotations

import numpy as np

from .. import kalman_batch as kb
from .. import kalman_model as km
from ..params import AlignmentParams
from ..units import DEG
from .base import TurnStep


class KalmanModel:
    """The parts of a Kalman filter variant that are not the filter's cycle.

    Class attributes
    ----------------
    method : str
        The method name (``AlignmentParams.method``) that runs this model.
    name : str
        What the estimator reports as its name (``kalman_consistent``, ...).
    variant : str
        The family of ``core.kalman_model.transition`` (``consistent`` or ``paper``), as
        the status reports it.
    n : int
        The number of states (``state_names`` names them).
    follows_turns : bool
        The model carries the platform's 180 deg turns (it asks for them) and its azimuth
        motion; a model that does not takes the platform as still, and the estimator
        restarts the runs that moved more than the jitter it allows.
    shared_covariance : bool
        The covariance does not depend on the data (linear model, shared schedule): one
        for all runs of a batch.
    checks_latitude : bool
        The model measures the horizontal Earth rate apart from the drifts, so its
        magnitude tests the latitude it was told.
    """

    method = ''
    name = ''
    variant = 'consistent'
    n = km.N_STATE
    follows_turns = False
    shared_covariance = True
    checks_latitude = False
    _CACHE = 64                       # transitions kept (distinct intervals and rates)

    def __init__(self, p: AlignmentParams, batch: int = 1):
        self.p = p
        self.B = batch
        self.Rm = km.measurement_noise(p)
        self.jitter = p.azimuth_jitter_deg * DEG
        self._transitions: dict = {}

    @property
    def state_names(self) -> tuple[str, ...]:
        return km.STATE_NAMES[:self.n]

    # ---------------------------------------------------------------- what a method answers
    @classmethod
    def prior_sd(cls, p: AlignmentParams) -> list[float]:
        """The prior sigma of every state (``core.kalman_model.prior_sd``)."""
        return km.prior_sd(p, cls.n)

    @classmethod
    def turn_times(cls, p: AlignmentParams) -> list[float] | None:
        """When the schedule turns the platform [s after start]; None: it never does."""
        return None

    def reset(self) -> None:
        """Forget the run's motion (a restart of every run)."""

    # ---------------------------------------------------------------- the model
    def transition(self, dt: float, rate: float = 0.0):
        """``(F, Q, na)`` over ``dt`` at platform rate ``rate`` (the nominal turn's).

        ``na = kb.active_rows(F)``: the rows of ``F`` that mix states, which the compiled
        predictions multiply by (kept with ``F``, not found again every step).  Cached per
        distinct interval and rate, from the rounded interval: stamps in whole ns and model
        times in float seconds give the same transition.
        """
        key = (round(dt * 1e6), round(rate * 1e9))
        if key not in self._transitions:
            if len(self._transitions) >= self._CACHE:
                self._transitions.pop(next(iter(self._transitions)))
            F, Q = km.transition(self.p, self.variant, key[1] * 1e-9, n=self.n, dt=key[0] * 1e-6)
            self._transitions[key] = (F, Q, kb.active_rows(F))
        return self._transitions[key]

    def measurement_variances(self, tilt) -> np.ndarray:
        """The variances of this sample's measurements, ``(m,)`` or per run ``(B, m)``.

        A still model does not carry the platform's azimuth motion, which turns the tilt
        (and steps V through ``k_n``) by the swing residual: that unmodelled motion,
        ``|tilt| jitter``, is measurement noise for it.
        """
        turn = np.hypot(tilt[:, 0], tilt[:, 1]) * self.jitter
        extra = np.stack([turn ** 2] * 2 + [(self.p.k_n_m_s * turn) ** 2] * 2, axis=1)
        return np.diag(self.Rm)[None, :] + extra

    def predict(self, x, P, dt: float, step: TurnStep, motion) -> tuple[np.ndarray, np.ndarray]:
        """Propagate ``x, P`` over the interval ``dt`` that ended at this sample.

        ``step`` is what the indexing did (``Estimator._track_turn``); ``motion`` the
        gimbal readings and commands about the interval (:class:`Motion`), for models
        that follow the platform's azimuth motion.
        """
        F, Q, na = self.transition(dt, step.rotation / dt)
        return kb.predict(x, P, F, Q, na)

    def after_update(self, x, P, t: float, gimbal, command: float, turning: bool):
        """A model's own measurements after the sample's update (none here): ``x, P`` and the
        runs whose data contradict the model (bool (B,)), which the estimator restarts."""
        return x, P, np.zeros(self.B, bool)

    def restart_runs(self, runs) -> None:
        """Runs ``runs`` (bool (B,)) start again (a full restart calls :meth:`reset`)."""

    # ---------------------------------------------------------------- the heading
    def sensor_error_gradient(self, done: float) -> tuple[int, float, int, float]:
        """The heading's gradient on the angle sensor's error states: ``(i_new, w_new, i_old,
        w_old)`` (index -1: no such state), ``done`` the share of the turn in progress."""
        return -1, 0.0, -1, 0.0

    def heading_variance_extra(self) -> float:
        """What the state does not carry of the heading's variance besides the reading's:
        the azimuth jitter of a still model."""
        return self.jitter ** 2


class StationaryModel(KalmanModel):
    """Eq. 2 as derived from the physics (``consistent``): the platform still, 10 states.

    In one position ``u_xi`` and ``ebar_x`` (``u_eta`` and ``ebar_y``) enter only as
    differences (observability rank 8): heading and east drift are not separable.
    """

    method = 'kalman'
    name = 'kalman_consistent'
    variant = 'consistent'


class PaperModel(KalmanModel):
    """Eq. 2 exactly as printed (``paper``): ``F = I + A h``, ``Q = I`` per step, 10 states.

    Its velocity rows drop terms eq. 2 implies, which makes it claim an observability
    the physical platform does not have (``core.kalman_model``).
    """

    method = 'kalman'
    name = 'kalman_paper'
    variant = 'paper'


class Motion:
    """The gimbal readings and nominal commands about one sample interval.

    Attributes
    ----------
    gimbal_prev, gimbal_now : ndarray (B,)
        The readings at the interval's start and end (None before the first).
    command_prev, command_now : float
        The nominal gimbal angle then and now (the turn in progress at its rate).
    """

    __slots__ = ('gimbal_prev', 'gimbal_now', 'command_prev', 'command_now')

    def __init__(self, gimbal_prev, gimbal_now, command_prev: float, command_now: float):
        self.gimbal_prev = gimbal_prev
        self.gimbal_now = gimbal_now
        self.command_prev = command_prev
        self.command_now = command_now
