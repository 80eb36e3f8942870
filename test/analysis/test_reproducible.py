"""Same numbers on every machine: a run's results do not depend on its batch, and a study
does not depend on the CPU's BLAS kernel.

A Monte Carlo study promises that run ``i`` is the same whatever the chunking and the
engine (resume, chunks and Dask rely on it).  That holds only if every per-run quantity
is reduced in a fixed order: a BLAS product over the run axis blocks and fuses by the
batch's shape and the CPU.  ``.ci/run`` runs the tests marked ``reproducibility`` under
two OpenBLAS kernels; the last test here runs a small study under both and compares.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from gyrocompass_ros.analysis.montecarlo.runs import scenario
from gyrocompass_ros.core import linalg as la
from gyrocompass_ros.core.estimators import REGISTRY, make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import run_alignment

pytestmark = pytest.mark.reproducibility

SHORT = {'position1_time_s': 40.0, 'position2_time_s': 40.0, 'window_s': 10.0}


def _traces(method: str, start: int, count: int, duration_s: float = 120.0):
    ap = AlignmentParams.from_mapping(SHORT, unknown='ignore')
    runs = scenario(PlatformParams(), count, 4, ap, start)       # biases drawn: every run differs
    traces, _ = run_alignment(PlatformModel(runs), [make_estimator(ap, count, method)], duration_s,
                              record_every=10)
    return traces[0]


@pytest.mark.parametrize('method', sorted(REGISTRY))
def test_a_run_is_the_same_bit_for_bit_in_any_batch(method):
    whole = _traces(method, 0, 12)
    part = _traces(method, 5, 5)
    alone = _traces(method, 7, 1)
    for name in ('error', 'sigma'):
        a = getattr(whole, name)
        assert np.array_equal(a[:, 5:10], getattr(part, name), equal_nan=True), name
        assert np.array_equal(a[:, 7:8], getattr(alone, name), equal_nan=True), name
    assert np.isfinite(whole.sigma[-1]).all()


@pytest.mark.parametrize('shared', [True, False])
def test_batched_products_are_per_run_and_agree_with_numpy(shared):
    rng = np.random.default_rng(3)
    n, m, B = 13, 4, 9
    x = rng.standard_normal((B, n))
    M = rng.standard_normal((m, n)) if shared else rng.standard_normal((B, m, n))
    A = rng.standard_normal((B, n, n))
    P = A @ np.swapaxes(A, 1, 2)
    Q = np.eye(m)
    y, S = la.rows(x, M), la.sandwich(M, P, Q)
    Mb = np.broadcast_to(M, (B, m, n))
    np.testing.assert_allclose(y, np.einsum('bij,bj->bi', Mb, x), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(S, Mb @ P @ np.swapaxes(Mb, 1, 2) + Q, rtol=1e-12, atol=1e-12)
    assert np.array_equal(S, np.swapaxes(S, 1, 2))                   # exactly symmetric
    for b in (0, 4, 8):                                              # a run alone: the same bits
        Mi = M if shared else M[b:b + 1]
        assert np.array_equal(la.rows(x[b:b + 1], Mi), y[b:b + 1])
        assert np.array_equal(la.sandwich(Mi, P[b:b + 1], Q), S[b:b + 1])
    # a shared J and a shared P stay shared
    assert la.sandwich(M if shared else M[0], P[:1]).shape == (1, m, m)


_STUDY = """
import json, sys
from pathlib import Path
from gyrocompass_ros.analysis.montecarlo.engines import LocalEngine
from gyrocompass_ros.analysis.montecarlo.study import StudySpec, run_study
spec = StudySpec(runs=6, methods=('double', 'kalman_two_position', 'kalman', 'single'), duration_s=120.0,
                 seed=11, chunk=4, every=20, params=%r)
print(json.dumps(run_study(spec, Path(sys.argv[1]), LocalEngine(1), progress=False, plots=False)['methods']))
""" % (SHORT,)


def _numbers(tree, path=()):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _numbers(v, path + (k,))
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield path, float(tree)


@pytest.mark.slow
def test_a_study_agrees_across_blas_kernels(tmp_path):
    """OpenBLAS's Haswell and Sandybridge kernels round differently; a study's summary
    agrees to 1e-9 relative (where a kernel is not available OpenBLAS takes its own)."""
    out = {}
    for kernel in ('Haswell', 'Sandybridge'):
        env = dict(os.environ, OPENBLAS_CORETYPE=kernel)
        r = subprocess.run([sys.executable, '-c', _STUDY, str(tmp_path / kernel)], env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        out[kernel] = dict(_numbers(json.loads(r.stdout.strip().splitlines()[-1])))
    a, b = out['Haswell'], out['Sandybridge']
    assert a.keys() == b.keys() and len(a) > 50
    for key, v in a.items():
        if 'timing' in key or key[-1] in ('cpu_s', 'wall_s'):
            continue
        assert v == pytest.approx(b[key], rel=1e-9, abs=1e-15), key
