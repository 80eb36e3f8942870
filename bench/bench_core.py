"""Benchmarks of the core: one Kalman step (filterpy vs batched) and the Monte Carlo study.

    python bench/bench_core.py [--runs 1000]

Prints figures; asserts nothing (targets: batched step <= 2 us per run, 1000-run Monte
Carlo of all methods <= 7 s on both cores).
"""
from __future__ import annotations

import argparse
import resource
import time

import numpy as np
from filterpy.kalman import KalmanFilter

from gyrocompass_ros.analysis import montecarlo
from gyrocompass_ros.analysis.engines import LocalEngine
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=1000)
    args = ap.parse_args(argv)
    print('== one Kalman step (predict + update)')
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
    summary = montecarlo.run(args.runs, ['double', 'kalman_two_position', 'kalman', 'single'], 900.0, 0,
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
