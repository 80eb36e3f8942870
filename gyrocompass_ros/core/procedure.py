"""Drive estimators over the platform model, batched: the offline alignment loop.

The same loop the alignment node runs over ROS topics, here over
:class:`~gyrocompass_ros.core.platform.PlatformModel` directly: sample, feed every
estimator, command the turn when the estimator's schedule wants it, step.  Used by the
tests, the Monte Carlo study and the benchmarks.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .estimators import Estimator, wrap_pi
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


def run_alignment(model: PlatformModel, estimator: Estimator, duration_s: float,
                  record_every: int = 1, progress=None) -> tuple[Trace, TruthTrace]:
    """Run one estimator over ``model`` (all its runs) for ``duration_s`` of sim time.

    The estimator decides when to turn (``wants_index``); the model turns.  Returns the
    estimator's trace and the truth, sampled every ``record_every`` steps.
    """
    n = int(round(duration_s / model.h)) + 1
    rows = []
    for k in range(n):
        s = model.sample()
        feed(estimator, s)
        if estimator.wants_index():
            model.command_index()
        if k % record_every == 0:
            rows.append((s.t, estimator.heading(s.gimbal_angle), estimator.azimuth_sigma.copy(),
                         estimator.drift.copy(), estimator.drift_sigma.copy(), s))
        if progress is not None:
            progress(k + 1, n)
        if k < n - 1:
            model.step()
    t = np.array([r[0] for r in rows])
    heading = np.array([r[1] for r in rows])
    truth = TruthTrace(
        t=t,
        vehicle_heading=np.array([r[5].vehicle_heading for r in rows]),
        drift=np.array([r[5].drift for r in rows]),
        alpha=np.array([r[5].alpha for r in rows]),
        velocity=np.array([r[5].true_velocity for r in rows]),
        gimbal_angle=np.array([r[5].gimbal_angle for r in rows]),
    )
    trace = Trace(
        name=estimator.name, t=t, heading=heading,
        sigma=np.array([r[2] for r in rows]),
        error=wrap_pi(heading - truth.vehicle_heading),
        drift=np.array([r[3] for r in rows]),
        drift_sigma=np.array([r[4] for r in rows]),
        time_aligned=estimator.time_aligned,
    )
    return trace, truth
