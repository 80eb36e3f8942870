"""Azimuth estimators, batched along a leading run axis (``base``, ``gyrocompass``, ``kalman``).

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
* :class:`KalmanEstimator` -- a Kalman filter of eq. 2 (``core.kalman_model``): the
  cycle (predict, gate, monitor, publish) over a model (``kalman_models``): the
  10-state :class:`StationaryModel` or :class:`PaperModel` (``kalman``, by
  ``kalman_variant``), or :class:`TurningModel` (``kalman_two_position``,
  :class:`TwoPositionKalman`), which runs through 180 deg turns with the turn in the
  model, which makes every state observable.

The Kalman filters use ``core.kalman_batch`` (filterpy's predict/update equations
over a run axis); run ``i`` of a batch is the single run with the same readings.
"""
from __future__ import annotations

from ..angles import wrap_pi  # noqa: F401  (the estimators' angle convention, for their users)
from ..params import AlignmentParams
from .base import UNALIGNED_SIGMA, Estimator, TurnStep, is_turning  # noqa: F401
from .gyrocompass import DoubleGyrocompass, SingleGyrocompass
from .kalman import KalmanEstimator, TwoPositionKalman
from .kalman_models import KalmanModel, PaperModel, StationaryModel  # noqa: F401
from .kalman_parked import ParkedModel  # noqa: F401
from .kalman_turning import TurningModel  # noqa: F401

# method name (AlignmentParams.method) -> the estimator class for it, which answers for the
# method: its schedule's turns (``turn_times(p)``), the name it reports (``label(p)``), the
# Kalman model it runs (``model_variant(p)``)
REGISTRY: dict[str, type[Estimator]] = {
    'double': DoubleGyrocompass,
    'single': SingleGyrocompass,
    'kalman': KalmanEstimator,
    'kalman_two_position': TwoPositionKalman,
}


def estimator_class(method: str) -> type[Estimator]:
    """The estimator class of ``method`` (ValueError for an unknown one)."""
    if method not in REGISTRY:
        raise ValueError(f"unknown method '{method}' (one of {', '.join(sorted(REGISTRY))})")
    return REGISTRY[method]


def make_estimator(p: AlignmentParams, batch: int = 1, method: str | None = None) -> Estimator:
    """The estimator for ``method`` (default ``p.method``), for ``batch`` runs."""
    return estimator_class(method or p.method)(p, batch)
