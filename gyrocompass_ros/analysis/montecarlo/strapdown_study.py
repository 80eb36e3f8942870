"""The strapdown methods' chunk of a Monte Carlo study (:mod:`.study`'s engines and outputs).

A chunk is a pure function of its task, as the platform's: the runs' parameters come from the
point's (a strapdown params file, e.g. ``config/strapdown_navigation.yaml``) with each run's
vehicle heading uniform from its own seed and its sensor errors drawn by the model from the
same seed; the batched model and estimators run through ``core.strapdown.procedure`` and the
traces are reduced in the worker (:class:`.reduce.ErrorStats`) like every other method's.
``every`` counts filter steps (``filter_step_s``, 1 s by default) between recorded times.
"""
from __future__ import annotations

import time

import numpy as np

from ...core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from ...core.strapdown.procedure import run_strapdown
from .reduce import chunk_arrays
from .runs import strapdown_scenario


def run_strapdown_chunk(task: dict) -> dict:
    """One task of strapdown methods -> the arrays the study stores (:func:`.study.run_chunk`'s)."""
    t0, c0 = time.perf_counter(), time.process_time()
    params = task['params']
    base = StrapdownParams.from_mapping(params, unknown='ignore')
    ap = StrapdownAlignmentParams.from_mapping(params, unknown='ignore')
    runs = strapdown_scenario(base, task['count'], task['seed'], task['start'])
    traces, _ = run_strapdown(runs, ap, task['methods'], task['duration_s'], record_every=task['every'])
    return chunk_arrays(task, traces, [r.vehicle_heading_deg for r in runs], np.zeros(len(runs)), t0, c0)
