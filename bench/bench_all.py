"""All benchmark figures in one run on this machine (prints; asserts nothing).

    python bench/bench_all.py [--runs 1000] [--real-time-factor 100]

1. a 15-min paper-case alignment (kalman_two_position) over real DDS: wall time, achieved
   real-time factor from t = 0, messages lost (target >= 95x of 100x, 0 lost; the main job
   runs every method with the recorder, and bench_node.py says where a sample's time goes);
2. offline analysis of the sample bag bags/paper_double (target <= 1 s);
3. the Monte Carlo study, 1000 runs x 4 methods on every core (target <= 7 s; bench_montecarlo.py
   has 1 vs 2 cores, Dask and the 10k/100k-run studies);
4. one Kalman step: filterpy for one run vs the batched estimator per run (target <= 2 us).

The recorder's throughput and memory have their own benchmark, bench/bench_recorder.py.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_core  # noqa: E402  (sibling script)

from gyrocompass_ros.main_job import runner  # noqa: E402
from gyrocompass_ros.analysis.cli import analyze  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def bench_dds(factor: float) -> None:
    options = runner.DemoOptions(real_time_factor=factor, methods=('kalman_two_position',), record_dir=None)
    context = runner.make_context()
    try:
        result, nodes = runner.run_method(context, options, 'kalman_two_position', None)
        nodes.destroy()
    finally:
        context.try_shutdown()
    print(f'  {result.t_end:.0f} s of sim time in {result.wall_s - result.start_s:.2f} s wall from t = 0 '
          f'({result.start_s:.2f} s before it): real-time factor {result.real_time_factor:.1f} '
          f'(requested {factor:g}), messages lost {sum(result.lost.values())}, '
          f'final error {result.error_deg:+.3f} deg, sigma {result.sigma_deg:.3f} deg')


def bench_analyze(bag: Path) -> None:
    args = [str(bag), '--no-plots', '--method', 'double']
    with contextlib.redirect_stdout(io.StringIO()):
        analyze.main(args)                               # warm up imports and caches
    best = float('inf')
    for _ in range(3):
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            rc = analyze.main(args)
        best = min(best, time.perf_counter() - t0)
    print(f'  analyze {bag.relative_to(ROOT)} (double, no plots): {best:.2f} s (exit {rc})')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=1000)
    ap.add_argument('--real-time-factor', type=float, default=100.0)
    args = ap.parse_args(argv)
    print('== 15-min alignment over real DDS (simulator + alignment node, one process)')
    bench_dds(args.real_time_factor)
    print('== offline analysis of a sample bag')
    bench_analyze(ROOT / 'bags' / 'paper_double')
    bench_core.main(['--runs', str(args.runs)])
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
