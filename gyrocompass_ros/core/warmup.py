"""Compile the numba kernels, or load them from numba's cache, before they are needed.

The core's compiled loops (``core.compiled.KERNELS``: the platform model, the Kalman
filters, ``linalg``, the strapdown core) are compiled by numba on their first call, in
every process whose cache does not hold them yet: several seconds on a fresh
install.  A node that did that at its first sample would be matched (and fed) long
before it could take the samples.  :func:`warm_up_estimator` and :func:`warm_up_platform`
run the real code paths once -- an estimator through a short synthetic alignment with a
180 deg turn, the platform model through a few steps and a turn -- so every kernel a
method uses is compiled, or loaded from the cache, with exactly the signatures the run
will use; the nodes call them before they create their subscriptions or publishers.

numba keeps its cache next to the source (``__pycache__/*.nbi, *.nbc``; or in
``NUMBA_CACHE_DIR``), keyed by the source file's contents and the CPU.  ``python -m
gyrocompass_ros.core.warmup`` compiles every kernel into it; ``setup.py``'s
``install_lib`` runs it at install time (``colcon build``), so the first start of an
installed node loads instead of compiling.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from . import linalg as la
from .estimators import make_estimator
from .params import METHODS, AlignmentParams, PlatformParams
from .schema import ParameterError
from .platform import PlatformModel, turn_steps
from .units import DEG, EARTH_RADIUS, EARTH_RATE

__all__ = ['WarmUp', 'kernel_counts', 'synthetic_alignment', 'warm_up_all', 'warm_up_estimator',
           'warm_up_platform']


@dataclass(frozen=True)
class WarmUp:
    """What a warm-up did: wall seconds, kernel signatures loaded from the cache and compiled."""
    seconds: float
    loaded: int
    compiled: int

    def __str__(self) -> str:
        return (f'{self.seconds:.2f} s ({self.loaded} kernels loaded from the numba cache, '
                f'{self.compiled} compiled)')


def _dispatchers():
    """The numba dispatchers of the core's kernels registered so far (``core.compiled``)."""
    from .compiled import HAVE_NUMBA, KERNELS
    return [k.compiled for k in KERNELS.values()] if HAVE_NUMBA else []


def kernel_counts() -> tuple[int, int]:
    """``(loaded, compiled)``: kernel signatures the core's dispatchers loaded from numba's
    cache and compiled in this process so far."""
    loaded = compiled = 0
    for d in _dispatchers():
        loaded += sum(d.stats.cache_hits.values())
        compiled += sum(d.stats.cache_misses.values())
    return loaded, compiled


def _measured(work) -> WarmUp:
    loaded0, compiled0 = kernel_counts()
    t0 = time.perf_counter()
    work()
    loaded, compiled = kernel_counts()
    return WarmUp(time.perf_counter() - t0, loaded - loaded0, compiled - compiled0)


def _short(p: AlignmentParams) -> AlignmentParams:
    """``p`` with a short schedule: a 2 s monitor window, a 4-step turn and 1 s windows and
    position 2 (so double gets through both positions to its answer), so a warm-up takes
    a few samples whatever the node's step, slew rate or window (the kernels' types do not
    depend on them)."""
    try:
        return replace(p, step_s=0.5, slew_rate_deg_s=90.0, monitor_window_s=2.0, index_count=1,
                       window_s=1.0, position2_time_s=1.0)
    except ParameterError:                 # pragma: no cover - the replacement is in range
        return p


def synthetic_alignment(p: AlignmentParams):
    """Readings ``(t, tilt, velocity, gimbal_angle, gimbal_rate)`` of a level platform at rest
    for ``monitor_window_s`` (so the innovation monitor runs), then a 180 deg turn at the
    slew rate, then a few samples at rest: one run, every interval ``step_s``."""
    h = p.step_s
    v = EARTH_RADIUS * EARTH_RATE * np.cos(p.latitude_deg * DEG)
    n_turn = turn_steps(p.slew_rate_deg_s, h)
    rest = max(4, int(np.ceil(p.monitor_window_s / h)))
    angle, k = 0.0, 0
    for phase, n in (('rest', rest), ('turn', n_turn), ('rest', 5)):
        for _ in range(n):
            rate = 0.0
            if phase == 'turn':
                rate = np.pi / (n_turn * h)
                angle += np.pi / n_turn
            chi = angle                    # the platform turns with the gimbal (vehicle still)
            yield (k * h, np.zeros((1, 2)), np.array([[v * np.cos(chi), v * np.sin(chi)]]),
                   np.array([angle]), np.array([rate]))
            k += 1


def warm_up_estimator(p: AlignmentParams, method: str | None = None) -> WarmUp:
    """Run a throw-away estimator of ``method`` (default ``p.method``) over
    :func:`synthetic_alignment` (of ``p`` with a short schedule), so the kernels it uses
    are compiled or loaded."""
    short = _short(p)

    def work():
        est = make_estimator(short, method=method)
        for reading in synthetic_alignment(short):
            est.update(*reading)
            est.wants_index()
            est.heading(reading[3])
        # the signatures a short synthetic run does not reach: a batch of states through a
        # matrix per run (the parked model's window measurement, P H^T)
        n = getattr(est, 'n', 2)
        la.rows(np.zeros((1, n)), np.zeros((1, n, n)))
    return _measured(work)


def warm_up_platform(p: PlatformParams) -> WarmUp:
    """Step a throw-away :class:`~gyrocompass_ros.core.platform.PlatformModel` of ``p``
    through a few samples and a turn, so its kernels are compiled or loaded."""
    def work():
        model = PlatformModel(p)
        model.sample()
        model.command_index()
        for _ in range(3):
            model.step()
            model.sample()
    return _measured(work)


def warm_up_all() -> WarmUp:
    """Every method's estimator (both Kalman variants) and the platform model."""
    def work():
        p = AlignmentParams()
        for method in METHODS:
            warm_up_estimator(p, method)
        warm_up_estimator(replace(p, kalman_variant='paper'), 'kalman')
        warm_up_platform(PlatformParams())
    return _measured(work)


def main() -> int:
    """``python -m gyrocompass_ros.core.warmup``: fill numba's cache with every kernel."""
    result = warm_up_all()
    print(f'gyrocompass_ros kernels ready in {result}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
