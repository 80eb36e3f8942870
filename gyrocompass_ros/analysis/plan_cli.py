"""``plan``: the fastest turn schedule that reaches a requested heading accuracy.

    plan --accuracy-deg 0.05
    plan --accuracy-deg 0.03 --latitude-deg 45 --random-drift-deg-h 0.005 --indexing-error-arcmin 1
    plan --accuracy-deg 0.1 --params-file config/paper.yaml --max-turns 3 --horizon-s 1800

For the parameters (a params file, then the sensor grade given as options), searches
schedules of up to ``--max-turns`` 180 deg turns on a ``--grid-s`` grid and prints the
one whose limit reaches the accuracy first, with its expected p95 vs time.

Assumptions: the limit is the optimal linear filter's sigma (``core.limit``: the
consistent model, every turn's servo error uniform within the indexing error); the
expected p95 of |error| is 1.96 sigma, exact for a Gaussian error and conservative when
the uniform servo error dominates (its p95 is 1.65 sigma); a real estimator reaches
the limit only if it is matched to the model (the two-position Kalman filter is about
2x above it, double gyrocompassing with fitted positions 1.2-1.5x, bench/bench_accuracy.py).
The search is a coordinate descent per number of turns (each turn's time scanned on
the grid in turn, from back-to-back turns at the start): a good schedule, not a proven
optimum.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ..core import limit
from ..core.schema import ParameterError
from ..core.units import DEG
from .limit_cli import P95, add_grade_options, params_from


def reach_time(p, turns, target_rad, horizon_s, **kw) -> tuple[float, float]:
    """First time from which 1.96 sigma stays within ``target_rad`` (inf: not by ``horizon_s``),
    and sigma at the end of the analysis."""
    t, s = limit.heading_sigma(p, turns, duration_s=horizon_s, stop_below=target_rad / P95, **kw)
    ok = P95 * s <= target_rad
    if not ok[-1]:
        return np.inf, float(s[-1])
    bad = np.flatnonzero(~ok)
    return (float(t[bad[-1] + 1]) if bad.size else float(t[0])), float(s[-1])


def search(p, target_rad, max_turns=4, grid_s=20.0, horizon_s=900.0, earliest_s=10.0, sweeps=1, **kw):
    """Best schedule with 1..max_turns turns; returns ``[(turns, reach time, final sigma)]``.

    For each number of turns: start from the turns back to back from ``earliest_s``, then
    move one turn at a time over its free interval on the ``grid_s`` grid (then 1/5 of
    it around the best), ``sweeps`` times.  A schedule that reaches the target scores
    its reach time; one that does not, the horizon scaled by how far its final p95 is
    from the target (so the search still heads for the most accurate schedule).
    """
    turn_s = limit.turn_steps(p.slew_rate_deg_s, p.step_s) * p.step_s
    gap = turn_s + p.step_s
    cache = {}

    def evaluate(turns):
        key = tuple(turns)
        if key not in cache:
            cache[key] = reach_time(p, list(turns), target_rad, horizon_s, **kw)
        return cache[key]

    def score(turns):
        t, s = evaluate(turns)
        return t if np.isfinite(t) else horizon_s * (1.0 + P95 * s / target_rad)

    def snap(v):
        return float(round(v / p.step_s) * p.step_s)

    out = []
    for k in range(1, max_turns + 1):
        turns = [snap(earliest_s + i * gap) for i in range(k)]
        if turns[-1] + turn_s > horizon_s:
            break
        for _ in range(sweeps):
            for i in range(k):
                lo = turns[i - 1] + gap if i else earliest_s
                hi = (turns[i + 1] - gap) if i + 1 < k else horizon_s - turn_s
                best = turns[i]
                for g in (grid_s, grid_s / 5):
                    centre = best
                    grid = np.arange(lo, hi + 1e-9, g) if g == grid_s else \
                        np.arange(max(lo, centre - grid_s), min(hi, centre + grid_s) + 1e-9, g)
                    for v in grid:
                        cand = turns[:i] + [snap(v)] + turns[i + 1:]
                        if score(cand) < score(turns[:i] + [best] + turns[i + 1:]):
                            best = snap(v)
                turns[i] = best
        out.append((list(turns), *evaluate(turns)))
        if len(out) > 1 and np.isfinite(out[-2][1]) and out[-1][1] >= out[-2][1]:
            break                                   # one more turn no longer helps
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='plan', description=__doc__.splitlines()[0])
    ap.add_argument('--accuracy-deg', type=float, required=True,
                    help='requested p95 of |heading error| [deg]')
    ap.add_argument('--max-turns', type=int, default=4)
    ap.add_argument('--grid-s', type=float, default=20.0, help='turn-time grid of the search [s]')
    ap.add_argument('--horizon-s', type=float, default=900.0, help='longest alignment considered [s]')
    ap.add_argument('--earliest-s', type=float, default=10.0,
                    help='earliest turn [s] (the limit assumes a level platform at the turns: '
                    'leave the levelling loop time with a large initial tilt)')
    ap.add_argument('--times', default='60,120,300,600,900', help='times of the p95 table [s]')
    add_grade_options(ap)
    args = ap.parse_args(argv)
    if args.accuracy_deg <= 0 or args.max_turns < 1 or args.grid_s <= 0 or args.horizon_s <= 0:
        print('plan: accuracy, max-turns, grid and horizon must be positive', file=sys.stderr)
        return 2
    try:
        p = params_from(args)
        kw = dict(accel_bias=not args.no_accel_bias, cumulative=args.cumulative)
        target = args.accuracy_deg * DEG
        found = search(p, target, args.max_turns, args.grid_s, args.horizon_s, args.earliest_s, **kw)
    except (OSError, ParameterError, ValueError) as err:
        print(f'plan: {err}', file=sys.stderr)
        return 2
    print(f"plan: p95 <= {args.accuracy_deg:g} deg; latitude {p.latitude_deg:g} deg, random drift "
          f"{p.random_drift_sigma_deg_h:g} deg/h (mu {p.random_drift_mu_per_s:g} 1/s), reading noise "
          f"{p.tilt_sigma:g} rad / {p.velocity_sigma:g} m/s, indexing error {p.indexing_error_arcmin:g}' "
          f"(expected p95 = {P95} sigma of the optimal linear filter)")
    for turns, t, s_end in found:
        reach = f'reached at {t:.1f} s' if np.isfinite(t) else \
            f'not reached: p95 {P95 * s_end / DEG:.4f} deg at {args.horizon_s:g} s'
        print(f"  {len(turns)} turn(s) at {', '.join(f'{v:g}' for v in turns)} s: {reach}")
    ok = [(t, turns) for turns, t, _ in found if np.isfinite(t)]
    times = [float(v) for v in args.times.split(',') if v.strip()]
    if ok:
        t_best, turns = min(ok, key=lambda v: (v[0], len(v[1])))
        print(f"fastest: turns at {', '.join(f'{v:g}' for v in turns)} s -> p95 <= {args.accuracy_deg:g} deg "
              f"from {t_best:.1f} s")
    else:
        turns = min(found, key=lambda v: v[2])[0]
        print(f'not reachable within {args.horizon_s:g} s with up to {args.max_turns} turns; '
              f"the most accurate schedule found, turns at {', '.join(f'{v:g}' for v in turns)} s, gives:")
    t, s = limit.heading_sigma(p, turns, duration_s=max(times + [args.horizon_s]), **kw)
    print(f"{'t [s]':>8s} {'sigma [deg]':>12s} {'p95 [deg]':>10s}")
    for x in sorted(set(times + ([t_best] if ok else []))):
        sx = limit.sigma_at(t, s, x)
        print(f'{x:8g} {sx / DEG:12.4f} {P95 * sx / DEG:10.4f}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
