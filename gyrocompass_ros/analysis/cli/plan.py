"""``plan``: the fastest turn schedule that reaches a requested heading accuracy.

    plan --accuracy-deg 0.05
    plan --accuracy-deg 0.03 --latitude-deg 45 --random-drift-deg-h 0.005 --indexing-error-arcmin 1
    plan --accuracy-deg 0.1 --params-file config/paper.yaml --max-turns 3 --horizon-s 1800

For the parameters (a params file, then the sensor grade given as options), searches
the schedules the Kalman filter runs -- up to ``--max-turns`` 180 deg turns, the first
at ``index_time_s`` and each later one ``index_period_s`` after the one before -- on a
``--grid-s`` grid, and prints the one whose limit reaches the accuracy first, whether it
holds to ``--horizon-s`` (with the azimuth drift unknown the heading walks after the last
turn; later turns hold it), the parameters that give it, and its expected p95 vs time.

Assumptions: the limit is the optimal linear filter's sigma (``core.limit``: the
consistent model, every turn's servo error uniform within the indexing error, the
azimuth drift and the start position's error unknown unless ``--motion-known``, a level
platform unless ``--initial-tilt-deg``); the expected p95 of |error| is 1.96 sigma,
exact for a Gaussian error and conservative when the uniform servo error dominates (its
p95 is 1.65 sigma); a real estimator reaches the limit only if it is matched to the
model (bench/bench_accuracy.py measures how close the project's come).  The search is
a coordinate descent per number of turns (the first turn's time, then the period,
scanned on the grid, from back-to-back turns at the start): a good schedule, not a
proven optimum.

``plan --strapdown``: the fastest schedule of rotations about the vertical that reaches the
p95 on ``limit --strapdown``'s model (a ``config/strapdown_*.yaml`` params file).

    plan --strapdown --params-file config/strapdown_tactical.yaml --accuracy-deg 5 --latitude-deg 30
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ...core import limit
from ...core.schema import ParameterError
from ...core.strapdown import limit as sl
from ...core.units import DEG
from .limit import (P95, add_grade_options, add_strapdown_options, limit_options, params_from, parse_turns,
                    strapdown_params)


def reach_time(p, turns, target_rad, horizon_s, hold_s=60.0, **kw) -> tuple[float, float, float]:
    """When 1.96 sigma first reaches ``target_rad`` and stays there ``hold_s`` (or to the
    horizon; inf: not by ``horizon_s``), sigma at the end of the analysis, and when it
    exceeds the target again after that (inf: not by the horizon; with the azimuth drift
    unknown sigma walks after the last turn)."""
    if kw.get('azimuth_drift') or kw.get('initial_tilt_rad') is not None:
        t, s = limit.sigma_over_headings(p, turns, horizon_s, n_headings=4, **kw)
    else:
        t, s = limit.heading_sigma(p, turns, duration_s=horizon_s, **kw)
    ok = P95 * s <= target_rad
    n = max(1, int(round(hold_s / p.step_s)))
    bad = np.concatenate([[0], np.cumsum(~ok)])
    # from step i, the next n steps (or those left) are all within the target
    held = [i for i in range(len(ok)) if ok[i] and bad[min(i + n, len(ok))] == bad[i]]
    if not held:
        return np.inf, float(s[-1]), np.inf
    first = held[0]
    lost = np.flatnonzero(~ok[first:])
    return float(t[first]), float(s[-1]), (float(t[first + lost[0]]) if lost.size else np.inf)


def periodic(first_s: float, count: int, period_s: float) -> list[float]:
    """The turn times of the Kalman schedule ``index_time_s``, ``index_count``, ``index_period_s``."""
    return [first_s + i * period_s for i in range(count)]


def search(p, target_rad, max_turns=4, grid_s=20.0, horizon_s=900.0, earliest_s=10.0, sweeps=2, report=None,
           hold_s=60.0, **kw):
    """Best schedule the filter can run, with 1..max_turns turns:
    ``[(turns, reach time, final sigma, time it is lost again)]``.

    The schedules are those of the node's parameters: a first turn at ``index_time_s``,
    each later one ``index_period_s`` after the one before.  For each number of turns:
    from the turns back to back at ``earliest_s``, the first turn's time and then the
    period are scanned over their ranges on the ``grid_s`` grid (then 1/5 of it around
    the best), ``sweeps`` times.  A schedule that reaches the target scores the time it
    first does; one that does not, the horizon scaled by how far its final p95 is from
    the target (so the search still heads for the most accurate schedule).
    ``report(*row)`` is called as each number of turns is done.
    """
    turn_s = limit.turn_steps(p.slew_rate_deg_s, p.step_s) * p.step_s
    gap = turn_s + p.step_s
    cache = {}

    def snap(v):
        return float(round(v / p.step_s) * p.step_s)

    def evaluate(first, count, period):
        key = (first, count, period)
        if key not in cache:
            cache[key] = reach_time(p, periodic(first, count, period), target_rad, horizon_s, hold_s, **kw)
        return cache[key]

    def score(first, count, period):
        t, s, _ = evaluate(first, count, period)
        return t if np.isfinite(t) else horizon_s * (1.0 + P95 * s / target_rad)

    def scan(lo, hi, best, at):
        """The best value in [lo, hi] of the coordinate ``at(v) -> (first, count, period)`` builds:
        on the grid, then on a fifth of it around the best."""
        for grid in (np.arange(lo, hi + 1e-9, grid_s), None):
            if grid is None:
                grid = np.arange(max(lo, best - grid_s), min(hi, best + grid_s) + 1e-9, grid_s / 5)
            for v in map(snap, grid):
                if score(*at(v)) < score(*at(best)):
                    best = v
        return best

    out = []
    for k in range(1, max_turns + 1):
        if earliest_s + (k - 1) * gap + turn_s > horizon_s:
            break
        first, period = snap(earliest_s), (snap(gap) if k > 1 else 0.0)     # back to back
        for _ in range(sweeps):
            last_first = horizon_s - turn_s - (k - 1) * max(period, gap)
            first = scan(earliest_s, last_first, first, lambda v: (v, k, period))
            if k > 1:
                longest = (horizon_s - turn_s - first) / (k - 1)
                period = scan(gap, longest, period, lambda v: (first, k, v))
        out.append((periodic(first, k, period), *evaluate(first, k, period)))
        if report is not None:
            report(*out[-1])
        if len(out) > 1 and np.isfinite(out[-2][1]) and out[-1][1] >= out[-2][1]:
            break                                   # one more turn no longer helps
    return out


def strapdown_plan(args) -> int:
    """``plan --strapdown``: the fastest schedule of rotations about the vertical that reaches
    ``--accuracy-deg`` (p95 = 1.96 sigma; ``limit --strapdown``'s model and options)."""
    try:
        mp, ap = strapdown_params(args)
        times = tuple(parse_turns(args.times))
    except (OSError, ParameterError, ValueError) as err:
        print(f'plan: {err}', file=sys.stderr)
        return 2
    target = args.accuracy_deg * DEG
    dur = mp.rotation_duration_s
    firsts = np.arange(max(args.earliest_s, 10.0), args.horizon_s, args.grid_s)
    cands = [()]
    for count in range(1, args.max_turns + 1):
        for first in firsts:
            periods = [0.0] if count == 1 else np.arange(dur + args.grid_s, args.horizon_s, 3 * args.grid_s)
            for period in periods:
                sched = tuple(first + j * period for j in range(count))
                if sched[-1] + dur <= args.horizon_s:
                    cands.append(sched)
    t, s = sl.heading_sigma_batch(ap, cands, args.horizon_s, mp.rotation_angle_deg, mp.rotation_rate_deg_s,
                                  mp.rotation_alternate)
    best = None
    for j, sched in enumerate(cands):
        ok = P95 * s[:, j] <= target
        for k in np.flatnonzero(ok):
            hold = (t >= t[k]) & (t <= t[k] + args.hold_s)
            if ok[hold].all():
                if best is None or t[k] < best[0] or (t[k] == best[0] and len(sched) < len(best[1])):
                    best = (float(t[k]), sched, j)
                break
    print(f'plan (strapdown): p95 <= {args.accuracy_deg:g} deg held {args.hold_s:g} s within '
          f'{args.horizon_s:g} s; '
          f'latitude {ap.latitude_deg:g} deg, gyro bias {ap.gyro_bias_deg_h:g} deg/h, ARW '
          f'{ap.gyro_arw_deg_rt_h:g} deg/sqrt(h); {len(cands)} schedules searched')
    if best is None:
        k_best = int(np.argmin(s[-1]))
        print(f'not reachable: the best p95 at {args.horizon_s:g} s is {P95 * s[-1, k_best] / DEG:.4f} deg '
              f'(rotations {",".join(f"{v:g}" for v in cands[k_best]) or "none"})')
        return 1
    when, sched, j = best
    at = ', '.join(f'{v:g}' for v in sched) or '-'
    print(f'reached at {when:g} s with {len(sched)} rotation(s) at {at} s')
    period = sched[1] - sched[0] if len(sched) > 1 else mp.rotation_period_s
    print(f'parameters: rotation_count: {len(sched)}, rotation_time_s: {sched[0] if sched else 0:g}, '
          f'rotation_period_s: {period:g}')
    print('expected p95 [deg]: ' + ', '.join(f'{x:g} s {P95 * sl.sigma_at(t, s[:, j], x) / DEG:.4f}'
                                            for x in times if x <= args.horizon_s))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='plan', description=__doc__.splitlines()[0])
    ap.add_argument('--accuracy-deg', type=float, required=True,
                    help='requested p95 of |heading error| [deg]')
    ap.add_argument('--max-turns', type=int, default=4)
    ap.add_argument('--grid-s', type=float, default=20.0, help='turn-time grid of the search [s]')
    ap.add_argument('--horizon-s', type=float, default=900.0, help='longest alignment considered [s]')
    ap.add_argument('--earliest-s', type=float, default=10.0, help='earliest first turn [s]')
    ap.add_argument('--hold-s', type=float, default=60.0,
                    help='the accuracy counts as reached once it holds this long (or to the horizon) [s]')
    ap.add_argument('--times', default='60,120,300,600,900', help='times of the p95 table [s]')
    add_grade_options(ap)
    add_strapdown_options(ap, plan=True)
    args = ap.parse_args(argv)
    if args.accuracy_deg <= 0 or args.max_turns < 1 or args.grid_s <= 0 or args.horizon_s <= 0:
        print('plan: accuracy, max-turns, grid and horizon must be positive', file=sys.stderr)
        return 2
    if args.strapdown:
        return strapdown_plan(args)
    try:
        p = params_from(args)
        kw = limit_options(args)
        target = args.accuracy_deg * DEG
        drift = ('the motion known, an exact start' if args.motion_known else
                 f"the azimuth drift unknown within {p.azimuth_drift_deg_h:g} deg/h, "
                 "the start position's error too" + (', the vehicle parked' if kw.get('parked') else ''))
        print(f'plan: p95 <= {args.accuracy_deg:g} deg for {args.hold_s:g} s within {args.horizon_s:g} s; '
              f'latitude {p.latitude_deg:g} deg, random drift {p.random_drift_sigma_deg_h:g} deg/h '
              f'(mu {p.random_drift_mu_per_s:g} 1/s), reading noise {p.tilt_sigma:g} rad / '
              f"{p.velocity_sigma:g} m/s, indexing error {p.indexing_error_arcmin:g}', "
              f'{drift} (expected p95 = {P95} sigma of the optimal linear filter)', flush=True)

        def report(turns, t, s_end, lost):
            reach = f'reached at {t:.1f} s' if np.isfinite(t) else \
                f'not reached: p95 {P95 * s_end / DEG:.4f} deg at {args.horizon_s:g} s'
            if np.isfinite(t):
                reach += (f', held to {args.horizon_s:g} s' if not np.isfinite(lost) else
                          f', above it again from {lost:.1f} s')
            print(f"  {len(turns)} turn(s) at {', '.join(f'{v:g}' for v in turns)} s: {reach}", flush=True)

        found = search(p, target, args.max_turns, args.grid_s, args.horizon_s, args.earliest_s, report=report,
                       hold_s=args.hold_s, **kw)
    except (OSError, ParameterError, ValueError) as err:
        print(f'plan: {err}', file=sys.stderr)
        return 2
    ok = [(t, turns) for turns, t, *_ in found if np.isfinite(t)]
    times = [float(v) for v in args.times.split(',') if v.strip()]
    if ok:
        t_best, turns = min(ok, key=lambda v: (v[0], len(v[1])))
        print(f"fastest: turns at {', '.join(f'{v:g}' for v in turns)} s -> p95 <= {args.accuracy_deg:g} deg "
              f"from {t_best:.1f} s")
        period = turns[1] - turns[0] if len(turns) > 1 else None
        print(f'  set: method kalman_two_position, index_time_s {turns[0]:g}, index_count {len(turns)}'
              + (f', index_period_s {period:g}' if period is not None else ''))
    else:
        turns = min(found, key=lambda v: v[2])[0]
        print(f'not reachable within {args.horizon_s:g} s with up to {args.max_turns} turns; '
              f"the most accurate schedule found, turns at {', '.join(f'{v:g}' for v in turns)} s, gives:")
    t, s = limit.sigma_over_headings(p, turns, duration_s=max(times + [args.horizon_s]), **kw)
    print(f"{'t [s]':>8s} {'sigma [deg]':>12s} {'p95 [deg]':>10s}")
    for x in sorted(set(times + ([t_best] if ok else []))):
        sx = limit.sigma_at(t, s, x)
        print(f'{x:8g} {sx / DEG:12.4f} {P95 * sx / DEG:10.4f}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
