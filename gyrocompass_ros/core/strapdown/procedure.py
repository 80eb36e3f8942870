"""Run strapdown estimators over the model, batched: the strapdown side of ``core.procedure``.

:func:`run_strapdown` feeds the model's blocks (one filter step of samples each) to the
estimators through the one offline feed loop, :func:`gyrocompass_ros.core.procedure.drive`
(which hands a strapdown estimator the whole block), and returns their
:class:`~gyrocompass_ros.core.procedure.Trace` against the true vehicle heading.
"""
from __future__ import annotations

import numpy as np

from ..procedure import drive
from .estimators import make_strapdown
from .model import StrapdownModel
from .params import StrapdownAlignmentParams, StrapdownParams


def model_blocks(model: StrapdownModel, duration_s: float, block_s: float):
    """The model's samples over ``duration_s`` (inclusive): the first alone, then blocks of
    ``block_s``, so block ``k`` ends at ``k block_s`` (the recorded times are whole steps)."""
    per = max(1, int(round(block_s / model.h)))
    total = int(round(duration_s / model.h)) + 1
    if model.k == 0 and total:
        yield model.block(1)
    while model.k < total:
        yield model.block(min(per, total - model.k))


def run_strapdown(runs, ap: StrapdownAlignmentParams, methods=('strapdown_kalman',),
                  duration_s: float = 900.0, record_every: int = 1, model: StrapdownModel | None = None):
    """Each method over ``runs`` (``StrapdownParams``, one per run) for ``duration_s``.

    Returns ``(traces, model)``: one :class:`Trace` per method, recorded every
    ``record_every`` blocks of ``ap.filter_step_s``.
    """
    runs = [runs] if isinstance(runs, StrapdownParams) else list(runs)
    model = model or StrapdownModel(runs)
    ests = [make_strapdown(ap, len(runs), m) for m in methods]
    fed = drive(ests, model_blocks(model, duration_s, ap.filter_step_s), None, record_every)
    t = np.array([b.stamp for b in fed.samples])
    truth = np.array([b.vehicle_heading for b in fed.samples])
    traces = [fed.trace(j, e, t, truth) for j, e in enumerate(ests)]
    for tr, e in zip(traces, ests):
        tr.extra['estimator'] = e
    return traces, model
