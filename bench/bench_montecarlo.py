"""Monte Carlo benchmarks on this machine (prints figures; asserts nothing).

    python bench/bench_montecarlo.py                       # steps, 1000 runs on 1/2 cores, LocalCluster
    python bench/bench_montecarlo.py --scale 10000,100000  # + large studies: wall time, peak RSS
    python bench/bench_montecarlo.py --skip steps,cores,dask --scale 100000 --scale-duration 60  # memory

1. one Kalman step (predict + update) per run: the 15-state two-position filter batched
   over N runs (compiled, and on its numpy reference paths) against filterpy's
   ``KalmanFilter`` and a plain per-run numpy loop with each run's own F and Q
   (``bench_core.bench_two_position_step``); the same for the 10-state model with a
   shared F; the estimators per run batched; the platform step per run, compiled vs its
   numpy reference; what the compiled loops buy in a study's chunk;
2. the paper-case study, 1000 runs x 4 methods, on 1 and 2 local cores (target <= 7 s on 2);
3. runs per second through a dask LocalCluster of 2 workers against the local engine;
4. with ``--scale``: studies of that many runs x 4 methods through the CLI in a fresh
   process: wall time and peak RSS of the main process and of the largest worker.

The machine has 2 cores shared with other work: figures vary by up to 2x between runs, and
the "parallel capacity" line says how much a second process can gain at the time.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_core  # noqa: E402  (sibling script)

from gyrocompass_ros.analysis.montecarlo.engines import DaskEngine, LocalEngine  # noqa: E402
from gyrocompass_ros.analysis.montecarlo.runs import scenario  # noqa: E402
from gyrocompass_ros.analysis.montecarlo.study import StudySpec, run_study  # noqa: E402
from gyrocompass_ros.core import kalman_model as km  # noqa: E402
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams  # noqa: E402
from gyrocompass_ros.core.platform import PlatformModel  # noqa: E402

METHODS = ('double', 'kalman_two_position', 'kalman', 'single')


def bench_plain_loop(n_runs: int = 100) -> float:
    """The batched equations run by run in a Python loop over (n, n) numpy arrays, per run [s]."""
    p = AlignmentParams()
    F, Q = km.transition(p, 'consistent')
    r = np.diag(km.measurement_noise(p))
    x = [np.zeros(km.N_STATE) for _ in range(n_runs)]
    P = [np.eye(km.N_STATE) * 1e-6 for _ in range(n_runs)]
    z = np.zeros(km.N_MEAS)

    def step():
        for b in range(n_runs):
            xb, Pb = F @ x[b], F @ P[b] @ F.T + Q
            for i in range(km.N_MEAS):
                Pi = Pb[:, i].copy()
                k = Pi / (Pi[i] + r[i])
                xb = xb + k * (z[i] - xb[i])
                Pb = Pb - np.outer(k, Pi)
            P[b] = 0.5 * (Pb + Pb.T)
            x[b] = xb
    return bench_core.best_of(step, repeat=3, number=5) / n_runs


def bench_kb_step(n_runs: int) -> float:
    """Batched predict + update, 10 states, one covariance per run, per run [s]."""
    return bench_core.bench_kb_step(n_runs)


def bench_platform_step(n_runs: int, compiled: bool) -> float:
    """One platform step + sample per run [s] (compiled loops or the numpy references)."""
    m = PlatformModel(scenario(PlatformParams(), n_runs, 0))
    step, sample = (m.step, m.sample) if compiled else (m._step_numpy, m._sample_numpy)

    def go():
        sample()
        step()
    go()
    return bench_core.best_of(go, repeat=3, number=100) / n_runs


def bench_numba_bought(runs: int = 250) -> None:
    """CPU of one chunk of every method group, compiled loops vs the numpy references, in turn."""
    from gyrocompass_ros.analysis.montecarlo import study as st
    from gyrocompass_ros.core import compiled
    task = dict(point=0, chunk=0, params={}, start=0, count=runs, seed=0, duration_s=900.0, every=10,
                draw_biases=False, bound_deg=0.1)
    st.run_chunk(dict(task, methods=('kalman_two_position',), count=2, duration_s=5.0))     # load the kernels
    cpu = {True: 0.0, False: 0.0}
    by_group = {}
    for group in st.schedule_groups(METHODS):
        for on in (True, False, True, False):                # interleaved: the same load for both
            with compiled.switched(on):
                t0 = time.process_time()
                st.run_chunk(dict(task, methods=group))
                dt = (time.process_time() - t0) / 2
            cpu[on] += dt
            by_group.setdefault('+'.join(group), {True: 0.0, False: 0.0})[on] += dt
    print(f'  one chunk of {runs} runs x 4 methods, CPU: compiled {cpu[True]:.2f} s, '
          f'numpy {cpu[False]:.2f} s '
          f'({cpu[False] / cpu[True]:.2f}x); per 1000 runs x 4 methods {cpu[True] * 1000 / runs:.1f} s vs '
          f'{cpu[False] * 1000 / runs:.1f} s of CPU')
    for g, c in by_group.items():
        print(f'    {g:22s} compiled {c[True]:5.2f} s, numpy {c[False]:5.2f} s ({c[False] / c[True]:.2f}x)')


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t0


def parallel_capacity(n: int = 40_000_000) -> None:
    """How much two processes gain on this machine: one pure-Python loop alone vs two at once."""
    solo = _burn(n)
    both = [t for _, t in LocalEngine(2).map_unordered(_burn, [n, n])]    # each loop's own time
    print(f'  a loop alone {solo:.2f} s, the same loop in two processes at once {max(both):.2f} s: '
          f'{2 * solo / max(both):.2f}x the work per second (2.00 on two free cores)')


def study(n: int, engine, seed: int = 0) -> tuple[float, dict]:
    spec = StudySpec(runs=n, methods=METHODS, seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = run_study(spec, Path(tmp) / 'mc', engine, progress=False, plots=False)
        return time.perf_counter() - t0, summary


def bench_scale(n: int, duration_s: float = 900.0) -> None:
    """``n`` runs x 4 methods through the CLI in a fresh process: wall, peak RSS, p95.

    A worker's peak RSS counts the pages it shares with the main process it was forked
    from (LocalEngine forks on Linux), so main + worker overstates the total.
    """
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / 'mc'
        t0 = time.perf_counter()
        subprocess.run([sys.executable, '-m', 'gyrocompass_ros.analysis.cli.montecarlo', '-n', str(n),
                        '--out', str(out), '--no-plots', '--no-progress', '--chunk', '500',
                        '--duration', f'{duration_s:g}'],
                       check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        timing = json.loads((out / 'timing.json').read_text())
        summary = json.loads((out / 'summary.json').read_text())
        disk = sum(f.stat().st_size for f in (out / 'chunks').iterdir()) / 2 ** 20
    at = summary['methods']['kalman_two_position']['at']
    t_rep = max(at, key=float) if '120' not in at else '120'
    print(f'  {n:6d} runs x 4 methods x {duration_s:g} s: {wall:7.1f} s wall ({n / wall:5.0f} runs/s), '
          f'peak RSS main {timing["peak_rss_mib"]:.0f} MiB, '
          f'largest worker {timing["peak_rss_largest_child_mib"]:.0f} MiB, chunk files {disk:.0f} MiB; '
          f'two-position p95 at {float(t_rep):g} s {at[t_rep]["p95_deg"]:.4f} deg')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=1000)
    ap.add_argument('--scale', default='', help='comma-separated run counts for the large studies')
    ap.add_argument('--scale-duration', type=float, default=900.0,
                    help='sim seconds per run of the large studies (shorter: a quick check of their memory)')
    ap.add_argument('--skip', default='', help='comma-separated parts to skip: steps,cores,dask')
    args = ap.parse_args(argv)
    skip = set(args.skip.split(','))
    if 'steps' not in skip:
        print('== one Kalman step (predict + update) per run')
        bench_core.print_two_position_step(args.runs)
        print('  10 states, shared F:')
        print(f'  filterpy KalmanFilter, one run                 '
              f'{bench_core.bench_filterpy_step() * 1e6:8.2f} us')
        print(f'  plain per-run numpy loop (100 runs)            {bench_plain_loop() * 1e6:8.2f} us')
        print(f'  kalman_batch, {args.runs} runs at once              '
              f'{bench_kb_step(args.runs) * 1e6:8.2f} us')
        for method in ('kalman', 'kalman_two_position'):
            print(f'  estimator {method:20s} {args.runs} runs  '
                  f'{bench_core.bench_batched_step(args.runs, method) * 1e6:8.2f} us')
        print('== one platform step + sample per run, 250 runs at once')
        print(f'  compiled (numba)                               '
              f'{bench_platform_step(250, True) * 1e6:8.2f} us')
        print(f'  numpy reference                                '
              f'{bench_platform_step(250, False) * 1e6:8.2f} us')
        print("== what numba bought (platform step/sample, the Kalman kernels, double's fit and tracker)")
        bench_numba_bought()
    if 'cores' not in skip:
        print('== parallel capacity of this machine')
        parallel_capacity()
        print(f'== paper case, {args.runs} runs x 4 methods, 15 min each (chunks of 250)')
        for w in (1, 2):
            wall, s = study(args.runs, LocalEngine(w))
            tp = s['methods']['kalman_two_position']['at']['120']
            print(f'  local engine, {w} process{"es" if w > 1 else "  "}: {wall:6.1f} s wall '
                  f'(CPU in chunks {sum(s["timing"]["cpu_s"].values()):.1f} s); '
                  f'two-position p95 at 2 min {tp["p95_deg"]:.4f} deg')
    if 'dask' not in skip:
        print(f'== runs per second, {args.runs} runs x 4 methods: LocalCluster (2 workers) '
              f'vs local engine (2)')
        wall_l, _ = study(args.runs, LocalEngine(2), seed=1)
        wall_d, _ = study(args.runs, DaskEngine('local:2'), seed=1)
        print(f'  local engine   {args.runs / wall_l:6.1f} runs/s ({wall_l:.1f} s)')
        print(f'  LocalCluster   {args.runs / wall_d:6.1f} runs/s ({wall_d:.1f} s, cluster start included)')
    for n in [int(v) for v in args.scale.split(',') if v.strip()]:
        if n == [int(v) for v in args.scale.split(',') if v.strip()][0]:
            print('== large studies through the CLI (local engine, every core, chunks of 500)')
        bench_scale(n, args.scale_duration)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
