"""Drive estimators over samples, batched: the one offline alignment loop.

:func:`drive` is the loop the alignment node runs over ROS topics (feed every estimator,
ask the schedules, command the turn), here over any source of samples: the
:class:`~gyrocompass_ros.core.platform.PlatformModel` (:func:`run_alignment`: the tests,
the Monte Carlo study, the benchmarks) or a bag's recorded readings
(``analysis.replay.bag_replay.run_over_samples``).  The node feeds the same estimators one
sample at a time from its input gate.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .angles import wrap_pi
from .estimators import Estimator
from .platform import PlatformModel


@dataclass
class Trace:
    """Time series of one estimator over a batch of runs (arrays ``(T, B)``)."""
    name: str
    t: np.ndarray
    heading: np.ndarray          # estimated vehicle heading [rad], nan before an estimate
    sigma: np.ndarray            # its sigma [rad]
    error: np.ndarray            # heading - truth, wrapped to [-pi, pi) [rad]
    drift: np.ndarray            # (T, B, 2) drift estimates [rad/s]
    drift_sigma: np.ndarray      # (T, B, 2)
    time_aligned: float | None = None
    extra: dict = field(default_factory=dict)

    def time_to(self, bound_rad: float) -> np.ndarray:
        """Per run, the first time after which ``|error|`` stays within ``bound_rad`` (nan: never)."""
        bad = ~(np.abs(self.error) <= bound_rad)             # nan counts as bad
        last_bad = np.where(bad.any(axis=0), bad.shape[0] - 1 - np.argmax(bad[::-1], axis=0), -1)
        out = np.full(bad.shape[1], np.nan)
        ok = last_bad < bad.shape[0] - 1
        out[ok] = self.t[last_bad[ok] + 1]
        return out


@dataclass
class TruthTrace:
    t: np.ndarray
    vehicle_heading: np.ndarray   # (T, B)
    drift: np.ndarray             # (T, B, 3)
    alpha: np.ndarray             # (T, B, 3)
    velocity: np.ndarray          # (T, B, 2) noise-free
    gimbal_angle: np.ndarray      # (T, B) reading


def feed(estimator: Estimator, s) -> None:
    """Give one sample's readings to an estimator (a model
    :class:`~gyrocompass_ros.core.platform.Sample` carries truth too, which never reaches it).
    An estimator with ``update_sample`` (the strapdown ones: a block of IMU samples) takes the
    sample whole."""
    take = getattr(estimator, 'update_sample', None)
    if take is not None:
        take(s)
        return
    estimator.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)


@dataclass
class Fed:
    """What :func:`drive` recorded: the samples and, per estimator, its output at each."""
    samples: list                 # the recorded samples, as the source gave them
    outputs: list                 # per estimator: [(heading, sigma, drift, drift_sigma, phase), ...]
    wanted_s: list                # per estimator: elapsed time its schedule first wanted a turn, or None

    def trace(self, j: int, est: Estimator, t, truth_heading) -> Trace:
        """Estimator ``j``'s :class:`Trace` at times ``t`` against ``truth_heading`` ``(T, B)``."""
        rows = self.outputs[j]
        heading = np.array([r[0] for r in rows])
        return Trace(name=est.name, t=t, heading=heading, sigma=np.array([r[1] for r in rows]),
                     error=wrap_pi(heading - truth_heading), drift=np.array([r[2] for r in rows]),
                     drift_sigma=np.array([r[3] for r in rows]), time_aligned=est.time_aligned)


def drive(estimators, samples, turn=None, record_every: int = 1, progress=None,
          total: int | None = None) -> Fed:
    """The one offline feed loop: every sample to every estimator, as the alignment node does.

    Each sample of ``samples`` (in order; anything with ``t``, ``tilt``, ``velocity``,
    ``gimbal_angle``, ``gimbal_rate``: a model :class:`Sample`, a bag's readings) goes to
    every estimator; then each schedule is asked whether it wants a turn, and if one does
    ``turn()`` is called (the model turns before its next step; without ``turn`` nothing
    can, and the estimators follow the recorded gimbal); every ``record_every``-th sample
    what a consumer would read of each estimator is kept.  ``samples`` may be a generator
    that steps a model after each sample it yields: the turn command comes first.

    Returns
    -------
    Fed
    """
    fed = Fed([], [[] for _ in estimators], [None] * len(estimators))
    for k, s in enumerate(samples):
        for est in estimators:
            feed(est, s)
        wants = [est.wants_index() for est in estimators]      # every schedule is asked
        for j, w in enumerate(wants):
            if w and fed.wanted_s[j] is None:
                fed.wanted_s[j] = estimators[j].elapsed
        if turn is not None and any(wants):
            turn()
        if k % record_every == 0:
            fed.samples.append(s)
            for j, est in enumerate(estimators):
                fed.outputs[j].append((est.heading(s.gimbal_angle), est.azimuth_sigma.copy(),
                                       est.drift.copy(), est.drift_sigma.copy(), est.phase))
        if progress is not None:
            progress(k + 1, total)
    return fed


def model_samples(model: PlatformModel, n: int):
    """``n`` samples of ``model``, stepping it after each one but the last (after the caller's
    turn command, which comes while the generator waits)."""
    for k in range(n):
        yield model.sample()
        if k < n - 1:
            model.step()


def run_alignment(model: PlatformModel, estimator, duration_s: float,
                  record_every: int = 1, progress=None):
    """Run estimators over ``model`` (all its runs) for ``duration_s`` of sim time.

    ``estimator`` is one :class:`Estimator` or a list of estimators that share the turn
    schedule (e.g. those that never turn); the model turns when one of them asks.
    Returns ``(trace, truth)`` for one estimator, ``(traces, truth)`` for a list,
    sampled every ``record_every`` steps.
    """
    estimators = list(estimator) if isinstance(estimator, (list, tuple)) else [estimator]
    n = int(round(duration_s / model.h)) + 1
    fed = drive(estimators, model_samples(model, n), model.command_index, record_every, progress, n)
    samples = fed.samples
    t = np.array([s.t for s in samples])
    truth = TruthTrace(
        t=t,
        vehicle_heading=np.array([s.vehicle_heading for s in samples]),
        drift=np.array([s.drift for s in samples]),
        alpha=np.array([s.alpha for s in samples]),
        velocity=np.array([s.true_velocity for s in samples]),
        gimbal_angle=np.array([s.gimbal_angle for s in samples]),
    )
    traces = [fed.trace(j, est, t, truth.vehicle_heading) for j, est in enumerate(estimators)]
    return (traces if isinstance(estimator, (list, tuple)) else traces[0]), truth
