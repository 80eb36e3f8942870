"""Drive estimators over the platform model, batched: the offline alignment loop.

The same loop the alignment node runs over ROS topics, here over
:class:`~gyrocompass_ros.core.platform.PlatformModel` directly: sample, feed every
estimator, command the turn when the estimator's schedule wants it, step.  Used by the
tests, the Monte Carlo study and the benchmarks.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .angles import wrap_pi
from .estimators import Estimator
from .platform import PlatformModel, Sample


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


def feed(estimator: Estimator, s: Sample) -> None:
    """Give one model sample to an estimator (readings only, never the truth)."""
    estimator.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)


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
    rows = []
    samples = []
    for k in range(n):
        s = model.sample()
        for est in estimators:
            feed(est, s)
        if any([est.wants_index() for est in estimators]):  # noqa: C419  (ask every estimator)
            model.command_index()
        if k % record_every == 0:
            samples.append(s)
            rows.append([(est.heading(s.gimbal_angle), est.azimuth_sigma.copy(), est.drift.copy(),
                          est.drift_sigma.copy()) for est in estimators])
        if progress is not None:
            progress(k + 1, n)
        if k < n - 1:
            model.step()
    t = np.array([s.t for s in samples])
    truth = TruthTrace(
        t=t,
        vehicle_heading=np.array([s.vehicle_heading for s in samples]),
        drift=np.array([s.drift for s in samples]),
        alpha=np.array([s.alpha for s in samples]),
        velocity=np.array([s.true_velocity for s in samples]),
        gimbal_angle=np.array([s.gimbal_angle for s in samples]),
    )
    traces = []
    for j, est in enumerate(estimators):
        heading = np.array([r[j][0] for r in rows])
        traces.append(Trace(
            name=est.name, t=t, heading=heading,
            sigma=np.array([r[j][1] for r in rows]),
            error=wrap_pi(heading - truth.vehicle_heading),
            drift=np.array([r[j][2] for r in rows]),
            drift_sigma=np.array([r[j][3] for r in rows]),
            time_aligned=est.time_aligned,
        ))
    return (traces if isinstance(estimator, (list, tuple)) else traces[0]), truth
