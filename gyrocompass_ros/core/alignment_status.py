"""The alignment's status (``/diagnostics``, status ``alignment``) from a snapshot, no ROS.

:func:`alignment_status` turns an :class:`AlignmentSnapshot` -- what the alignment node
knows at one moment: the estimator's result, the input gate's counts, stale topics, the
turn commanding -- into the level, the one-line message and the key/values that the
node publishes (README, "Integrity": which level and message mean what).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .angles import heading_deg
from .estimators import REGISTRY
from .params import AlignmentParams
from .units import DEG_PER_H

OK, WARN, ERROR = 0, 1, 2          # diagnostic_msgs/DiagnosticStatus levels


@functools.lru_cache(maxsize=64)      # built at every status report: the params are validated
def variant_name(method: str, kalman_variant: str) -> str:
    """The Kalman model a method runs ('' for none, and for the methods of other inputs, e.g. the
    strapdown ones), as its estimator answers (``Estimator.model_variant``)."""
    if method not in REGISTRY:
        return ''
    return REGISTRY[method].model_variant(AlignmentParams(kalman_variant=kalman_variant))


@dataclass(frozen=True)
class AlignmentSnapshot:
    """What the status is made of.

    Attributes
    ----------
    method, kalman_variant : str
        The alignment parameters of that name.
    phase : str
        ``waiting`` before the first sample, then the estimator's phase.
    result : str
        ``aligning``, ``aligned`` or ``failed``.
    deadline_s : float
        Elapsed time by which the alignment must be aligned [s].
    samples : int
        Samples fed since the last restart.
    stamp_s : float
        Stamp of the last sample fed [s] (nan before any).
    heading : float
        Last published heading [rad] (nan before any).
    sigma : float
        The estimator's heading sigma [rad].
    elapsed : float
        The estimator's elapsed time [s].
    time_aligned : float or None
        Elapsed time at which it became aligned, None before.
    drift, drift_sigma : ndarray (2,)
        Estimated x/y gyro drifts and their sigmas [rad/s].
    rejected : Mapping of str to int
        Messages and measurements not used, by reason (missing reasons count 0).
    rejected_samples : int
        Sensor messages rejected (all reasons of the input gate).
    gaps, missing : int
        Gaps in the samples and the steps missing in them.
    inconsistent, degraded : bool
        The innovations fail their chi-square test; a gap or rejection in the last 30 s.
    estimator_restarts : int
        Restarts by the estimator itself (gap, inconsistency, lost estimate).
    last_restart : str
        The estimator's last restart and its reason.
    unmatched : int
        Samples dropped for a missing partner message.
    stale : Sequence of str
        Stale sensor topics, sorted.
    index_given_up : bool
        The turn's calls were given up.
    index_status : str
        The turn commanding's status.
    restarts : int
        Restarts of the alignment since the node started.
    """
    method: str
    kalman_variant: str
    phase: str
    result: str
    deadline_s: float
    samples: int
    stamp_s: float
    heading: float
    sigma: float
    elapsed: float
    time_aligned: float | None
    drift: np.ndarray
    drift_sigma: np.ndarray
    rejected: Mapping[str, int]
    rejected_samples: int
    gaps: int
    missing: int
    inconsistent: bool
    degraded: bool
    estimator_restarts: int
    last_restart: str
    unmatched: int
    stale: Sequence[str]
    index_given_up: bool
    index_status: str
    restarts: int


def alignment_status(s: AlignmentSnapshot) -> tuple[int, str, dict[str, str]]:
    """``(level, message, values)`` of the ``alignment`` status (level OK, WARN or ERROR)."""
    stale = list(s.stale)
    sigma_deg = min(math.degrees(float(s.sigma)), 180.0)
    result = s.result
    lost = s.samples and not np.isfinite(s.sigma)
    if lost:
        level, message = ERROR, 'estimate lost (not finite)'
    elif stale and result != 'aligned':
        level, message = ERROR, f'stale: {", ".join(stale)}'
    elif stale:
        level, message = WARN, (
            f'inputs stopped ({", ".join(stale)}); last heading {heading_deg(s.heading):.3f} deg, '
            f'sigma {sigma_deg:.3f} deg')
    elif result == 'failed':
        level, message = ERROR, (
            f'not aligned within {s.deadline_s:g} s '
            f'(sigma {sigma_deg:.3g} deg)')
    elif s.inconsistent:
        level, message = WARN, (
            f'inconsistent: innovations fail their chi-square test, sigma inflated to '
            f'{sigma_deg:.3g} deg')
    elif result == 'aligned' and s.degraded:
        level, message = WARN, (
            f'aligned, inputs degraded ({s.gaps} gaps, {s.rejected_samples} rejected): '
            f'heading {heading_deg(s.heading):.3f} deg, sigma {sigma_deg:.3f} deg')
    elif result == 'aligned':
        level, message = OK, (
            f'aligned: heading {heading_deg(s.heading):.3f} deg, sigma {sigma_deg:.3f} deg')
    else:
        level, message = WARN, f'aligning ({s.phase}), sigma {sigma_deg:.3g} deg'
    if s.index_given_up:
        # before a result the alignment cannot go on; after it (a later turn of a
        # multi-position schedule) the heading holds and only stops improving
        level = max(level, WARN if result == 'aligned' else ERROR)
        message += f'; platform/index {s.index_status}'
    drift = s.drift / DEG_PER_H
    drift_sigma = s.drift_sigma / DEG_PER_H
    values = {
        'phase': s.phase,
        'method': s.method,
        'variant': variant_name(s.method, s.kalman_variant),
        'heading_deg': f'{heading_deg(s.heading):.4f}' if math.isfinite(s.heading) else 'nan',
        'heading_sigma_deg': f'{sigma_deg:.4f}',
        'elapsed_s': f'{s.elapsed:.1f}',
        'time_aligned_s': f'{s.time_aligned:.1f}' if s.time_aligned is not None else '',
        'result': result,
        'stamp_s': f'{s.stamp_s:.1f}' if s.samples else '',
        'samples': str(s.samples),
        'rejected_samples': str(s.rejected_samples),
        'rejected_nonfinite': str(s.rejected['nonfinite']),
        'rejected_malformed': str(s.rejected['malformed']),
        'rejected_out_of_order': str(s.rejected['out_of_order']),
        'rejected_future': str(s.rejected['future']),
        'rejected_implausible': str(s.rejected['implausible']),
        'rejected_frame': str(s.rejected['frame']),
        'rejected_duplicate': str(s.rejected['duplicate']),
        'rejected_conflict': str(s.rejected['conflict']),
        'rejected_innovation': str(s.rejected['innovation']),
        'gaps': str(s.gaps),
        'missing_samples': str(s.missing),
        'consistent': 'no' if s.inconsistent else 'yes',
        'estimator_restarts': str(s.estimator_restarts),
        'last_restart': s.last_restart,
        'unmatched_samples': str(s.unmatched),
        'stale_topics': ', '.join(stale),
        'index': s.index_status,
        'restarts': str(s.restarts),
        'drift_x_deg_h': f'{drift[0]:.4f}',
        'drift_y_deg_h': f'{drift[1]:.4f}',
        'drift_sigma_deg_h': f'{max(drift_sigma):.4f}',
    }
    return level, message, values
