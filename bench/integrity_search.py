"""Integrity over the parameter space, searched wide: misleading headings per method.

Draws ``--points`` points of :func:`gyrocompass_ros.analysis.integrity.integrity_space.points`
(every parameter within its schema range, settings told right and wrong, input faults),
runs each for its method over ``--runs`` random headings and prints the tally per
method and the worst points with their parameters.  The CI test
(``test/analysis/test_integrity_space.py``) runs the same search on a small budget.

    python bench/integrity_search.py --points 2000 --runs 8
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict

from hypothesis import HealthCheck, Phase, given, settings

from gyrocompass_ros.analysis.integrity.integrity_space import METHODS, check, points


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--points', type=int, default=200)
    ap.add_argument('--runs', type=int, default=8, help='runs (random headings) per point')
    ap.add_argument('--duration', type=float, default=600.0, help='sim seconds per run')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--worst', type=int, default=10, help='worst points to print')
    ap.add_argument('--methods', default=','.join(METHODS))
    args = ap.parse_args(argv)
    methods = tuple(args.methods.split(','))
    results = []
    t0 = time.perf_counter()

    @settings(max_examples=args.points, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(points(methods))
    def search(point):
        method, case = point
        results.append(check(method, case, n_runs=args.runs, duration_s=args.duration, seed=args.seed))
        if len(results) % 25 == 0:
            print(f'  {len(results)} points, {time.perf_counter() - t0:.0f} s', file=sys.stderr, flush=True)

    search()
    tally = defaultdict(lambda: [0, 0, 0, 0.0])
    for r in results:
        row = tally[r.method]
        row[0] += 1
        row[1] += r.misleading > 0
        row[2] += r.misleading
        row[3] = max(row[3], r.worst_ratio)
    wall = time.perf_counter() - t0
    print(f'{len(results)} points x {args.runs} runs of {args.duration:g} s in {wall:.0f} s')
    print('| method | points | points with a misleading run | misleading runs | worst |error|/sigma |')
    print('|---|---|---|---|---|')
    for m in methods:
        n, bad, runs, worst = tally[m]
        print(f'| {m} | {n} | {bad} | {runs} | {worst:.2f} |')
    print(f'\nworst {args.worst} points:')
    def badness(r):
        return r.worst_ratio if r.worst_ratio == r.worst_ratio else 0.0       # nan: nothing published

    for r in sorted(results, key=badness, reverse=True)[:args.worst]:
        t, e, s = r.worst
        print(f'- {r.worst_ratio:.1f} sigma ({r.misleading}/{r.runs} runs; t {t:.0f} s, error {e:+.3f} deg, '
              f'sigma {s:.3f} deg) {r.case.name}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
