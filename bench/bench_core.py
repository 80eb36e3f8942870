"""Benchmarks of the core: one Kalman step (filterpy vs batched) and the Monte Carlo study.

    python bench/bench_core.py [--runs 1000]

Prints figures; asserts nothing (targets: the two-position step <= 2.5 us per run on one
core, 1000-run Monte Carlo of all methods <= 7 s on both cores).

The two-position comparison (:func:`bench_two_position_step`) times, in the same run,
one predict + update of the 15-state filter per run: the batched estimator (compiled
kernels), the same step through the numpy reference paths, filterpy's
``KalmanFilter.predict``/``update`` run by run, and a plain per-run numpy loop, the
last two with each run's own transition and process noise as the batched filter built
them at that step (``F = T F T + DFx g^T``, ``Q + doubt2 DFx DFx^T``), the same ``H``
(the first four states) and ``R``.
"""
from __future__ import annotations

import argparse
import resource
import time

import numpy as np
from filterpy.kalman import KalmanFilter

from gyrocompass_ros.analysis.montecarlo import study
from gyrocompass_ros.analysis.montecarlo.engines import LocalEngine
from gyrocompass_ros.core import kalman_batch as kb
from gyrocompass_ros.core import kalman_model as km
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel


def best_of(fn, repeat=5, number=200):
    """Best mean time of ``number`` calls over ``repeat`` tries [s]."""
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def bench_filterpy_step() -> float:
    """One predict+update of filterpy's KalmanFilter with the consistent 10-state model."""
    p = AlignmentParams()
    kf = KalmanFilter(dim_x=km.N_STATE, dim_z=km.N_MEAS)
    kf.F, kf.Q = km.transition(p, 'consistent')
    kf.H, kf.R = km.measurement_matrix(), km.measurement_noise(p)
    kf.P *= 1e-6
    z = np.zeros(km.N_MEAS)

    def step():
        kf.predict()
        kf.update(z)
    return best_of(step)


def bench_batched_step(n_runs: int, method: str) -> float:
    """One estimator update (predict + update) for ``n_runs`` runs at once, per run [s]."""
    runs = [PlatformParams(vehicle_heading_deg=float(h), seed=i)
            for i, h in enumerate(np.linspace(0, 360, n_runs, endpoint=False))]
    model = PlatformModel(runs)
    est = make_estimator(AlignmentParams(), n_runs, method)
    samples = []
    for _ in range(60):
        samples.append(model.sample())
        model.step()
    for s in samples[:50]:                       # past the first sample
        est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
    s = samples[-1]
    state = (est.x.copy(), est.P.copy())
    t = [s.t]

    def step():
        t[0] += 0.5
        est.update(t[0], s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
    per_call = best_of(step, number=50)
    est.x, est.P = state
    return per_call / n_runs


def _two_position_batch(n_runs: int, steps: int = 60):
    """A two-position estimator of ``n_runs`` runs 50 samples in, and its next sample."""
    runs = [PlatformParams(vehicle_heading_deg=float(h), seed=i)
            for i, h in enumerate(np.linspace(0, 360, n_runs, endpoint=False))]
    model = PlatformModel(runs)
    est = make_estimator(AlignmentParams(), n_runs, 'kalman_two_position')
    samples = []
    for _ in range(steps):
        samples.append(model.sample())
        model.step()
    for s in samples[:50]:
        est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
    return est, samples[50]


def _per_run_models(est, s):
    """Each run's ``(F, Q)`` of the batched filter's next predict, (B, n, n) each, and ``z`` (B, 4)."""
    captured = {}
    predict_each = kb.predict_each

    def grab(x, P, Fb, cols, Q):
        Fc = Fb.copy()
        for j, c in cols.items():
            Fc[:, :, j] += c
        captured.update(F=Fc, Q=np.broadcast_to(Q, Fc.shape).copy())
        return predict_each(x, P, Fb, cols, Q)
    x, P = est.x.copy(), est.P.copy()
    kernel, kb.predict_each = km._two_position_kernel, grab
    km._two_position_kernel = None                         # the numpy path, which builds them
    try:
        est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
    finally:
        km._two_position_kernel, kb.predict_each = kernel, predict_each
    est.x, est.P = x, P
    return captured['F'], captured['Q'], np.concatenate([s.tilt, s.velocity], axis=1)


def bench_two_position_step(n_runs: int = 1000, loop_runs: int = 200) -> dict:
    """One predict + update of the 15-state two-position filter per run [s], four ways.

    ``batched``: ``KalmanEstimator.update`` for ``n_runs`` runs at once (the compiled
    kernels; all of the estimator's step: turn tracking, gate, monitor, sigma);
    ``kernels``: its predict and update kernels alone; ``numpy``: the estimator's step on
    its numpy reference paths; ``filterpy`` and ``loop``: ``loop_runs`` runs one by one.
    """
    from gyrocompass_ros.core import compiled
    from gyrocompass_ros.core.estimators import kalman_turning as kt
    est, s = _two_position_batch(n_runs)
    state = (est.x.copy(), est.P.copy())
    t = [s.t]

    def step():
        t[0] += 0.5
        est.update(t[0], s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
    out = {'batched': best_of(step, number=20) / n_runs}
    est.x, est.P = state[0].copy(), state[1].copy()
    F, Q, na = est.model.transition(0.5)
    w = np.zeros(n_runs)
    z = np.concatenate([s.tilt, s.velocity], axis=1)
    r = np.diag(est.model.Rm)
    force = np.zeros(z.shape, bool)

    def kernels():
        x, P = kt.two_position_predict(est.x, est.P, F, Q, na, 0.5, 0.0, est.p.k_n_m_s, w, w, w,
                                       est.model._w_bound, 0.5 / 12, 0.0, 0.0)
        kb.update_gated(x, P, z, r, est.p.innovation_gate, force, with_finite=True)
    out['kernels'] = best_of(kernels, number=20) / n_runs
    with compiled.switched(False):
        out['numpy'] = best_of(step, repeat=3, number=5) / n_runs
    est.x, est.P = state
    est2, s2 = _two_position_batch(loop_runs)
    Fb, Qb, zb = _per_run_models(est2, s2)
    H, R, gate2 = km.measurement_matrix(km.N_TWO_POSITION), est2.model.Rm, est2.p.innovation_gate ** 2
    filters = []
    for b in range(loop_runs):
        kf = KalmanFilter(dim_x=km.N_TWO_POSITION, dim_z=km.N_MEAS)
        kf.x, kf.P, kf.F, kf.Q, kf.H, kf.R = est2.x[b].copy(), est2.P[b].copy(), Fb[b], Qb[b], H, R
        filters.append(kf)

    def filterpy_step():
        for b, kf in enumerate(filters):
            kf.predict()
            kf.update(zb[b])
    out['filterpy'] = best_of(filterpy_step, repeat=3, number=3) / loop_runs
    xs, Ps = [est2.x[b].copy() for b in range(loop_runs)], [est2.P[b].copy() for b in range(loop_runs)]
    rv = np.diag(R)

    def loop_step():                     # the batched equations run by run (gated scalar updates)
        for b in range(loop_runs):
            xb, Pb = Fb[b] @ xs[b], Fb[b] @ Ps[b] @ Fb[b].T + Qb[b]
            for i in range(km.N_MEAS):
                Pi = Pb[:, i].copy()
                s_i = Pi[i] + rv[i]
                y = zb[b, i] - xb[i]
                if y * y <= gate2 * s_i:
                    k = Pi / s_i
                    xb = xb + k * y
                    Pb = Pb - np.outer(k, Pi)
            Ps[b] = 0.5 * (Pb + Pb.T)
            xs[b] = xb
    out['loop'] = best_of(loop_step, repeat=3, number=3) / loop_runs
    return out


def bench_kb_step(n_runs: int) -> float:
    """Bare batched predict+update (10 states), per run [s]."""
    p = AlignmentParams()
    F, Q = km.transition(p, 'consistent')
    R = km.measurement_noise(p)
    x = np.zeros((n_runs, km.N_STATE))
    P = np.broadcast_to(np.eye(km.N_STATE) * 1e-6, (n_runs, km.N_STATE, km.N_STATE)).copy()
    z = np.zeros((n_runs, km.N_MEAS))

    def step():
        x2, P2 = kb.predict(x, P, F, Q)
        kb.update_direct(x2, P2, z, R)
    return best_of(step, number=50) / n_runs


def print_two_position_step(n_runs: int) -> None:
    """The two-position comparison, per run and step [us]."""
    t = bench_two_position_step(n_runs)
    print('  two-position filter (15 states), per run and step (target <= 2.5 us):')
    print(f'    batched estimator, {n_runs} runs, compiled          {t["batched"] * 1e6:8.2f} us'
          f'   (its predict + update kernels alone {t["kernels"] * 1e6:.2f} us)')
    print(f'    batched estimator, {n_runs} runs, numpy references  {t["numpy"] * 1e6:8.2f} us')
    print(f'    filterpy KalmanFilter predict/update, run by run  {t["filterpy"] * 1e6:8.2f} us')
    print(f'    plain numpy loop, run by run                      {t["loop"] * 1e6:8.2f} us')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=1000)
    args = ap.parse_args(argv)
    print('== one Kalman step (predict + update)')
    print_two_position_step(args.runs)
    print(f'  filterpy KalmanFilter, 10 states, one run          {bench_filterpy_step() * 1e6:8.1f} us')
    print(f'  kalman_batch, 10 states, per run of {args.runs:5d}           '
          f'{bench_kb_step(args.runs) * 1e6:8.2f} us')
    for method in ('kalman', 'kalman_two_position'):
        print(f'  estimator {method:20s} per run of {args.runs:5d}  '
              f'{bench_batched_step(args.runs, method) * 1e6:8.2f} us   (one run: '
              f'{bench_batched_step(1, method) * 1e6:.1f} us)')
    print(f'== Monte Carlo, {args.runs} runs x 4 methods, 15 min each, every core '
          f'(bench/bench_montecarlo.py: 1 vs 2 cores, Dask, 100k runs)')
    t0 = time.perf_counter()
    summary = study.run(args.runs, ['double', 'kalman_two_position', 'kalman', 'single'], 900.0, 0,
                             250, 10, {}, None, engine=LocalEngine())
    wall = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f'  wall {wall:.1f} s, peak RSS {rss:.0f} MiB (largest worker {child:.0f} MiB)')
    for m, cpu in summary['timing']['cpu_s'].items():
        print(f'  {m:20s} {cpu:5.1f} s CPU (runs of one model shared evenly)')
    tp = summary['methods']['kalman_two_position']['at']['120']
    print(f'  two-position at 2 min: p95 {tp["p95_deg"]:.3f} deg, RMS {tp["rms_deg"]:.3f} deg, '
          f'sigma {tp["sigma_rms_deg"]:.3f} deg, NEES {tp["nees"]:.2f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
