"""``limit --strapdown`` and ``plan --strapdown``: the strapdown covariance limit
(``core.strapdown.limit``: the fine filter's model, the optimal filter fed every interval) for
rotation schedules, beside the closed forms of DESIGN.md §8; and the fastest schedule of
rotations about the vertical that reaches a requested p95.

    limit --strapdown --params-file config/strapdown_navigation.yaml --rotations 60 --rotations 60,240
    plan --strapdown --params-file config/strapdown_tactical.yaml --accuracy-deg 5 --latitude-deg 30

A schedule is the model's: ``rotation_count`` rotations of ``rotation_angle_deg`` (180) at the
peak rate ``rotation_rate_deg_s``, the first at ``rotation_time_s``, each ``rotation_period_s``
after the one before, alternately back; p95 is 1.96 sigma (a Gaussian error).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from ..core.schema import ParameterError, load_yaml
from ..core.strapdown import limit as sl
from ..core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from ..core.units import DEG

P95 = 1.96


def add_options(ap: argparse.ArgumentParser, plan: bool = False) -> None:
    ap.add_argument('--strapdown', action='store_true',
                    help='the strapdown IMU (a config/strapdown_*.yaml params file) instead of the platform')
    if not plan:
        ap.add_argument('--rotations', action='append',
                        help='strapdown: comma-separated rotation start times [s] (repeatable; "" for none)')


def _params(args):
    values = load_yaml(args.params_file) if args.params_file else {}
    if getattr(args, 'latitude_deg', None) is not None:
        values = {**values, 'latitude_deg': args.latitude_deg}
    return (StrapdownParams.from_mapping(values, unknown='ignore'),
            StrapdownAlignmentParams.from_mapping(values, unknown='ignore'))


def _times(text: str) -> tuple:
    return tuple(float(v) for v in text.split(',') if v.strip())


def limit_main(args) -> int:
    try:
        mp, ap = _params(args)
        times = _times(args.times)
        default = ','.join(f'{mp.rotation_time_s + j * mp.rotation_period_s:g}'
                           for j in range(mp.rotation_count))
        schedules = [_times(s) for s in (args.rotations or [default, ''])]
    except (OSError, ParameterError, ValueError) as err:
        print(f'limit: {err}', file=sys.stderr)
        return 2
    t, s = sl.heading_sigma_batch(ap, schedules, max(times), mp.rotation_angle_deg, mp.rotation_rate_deg_s,
                                  mp.rotation_alternate)
    print(f'strapdown heading sigma [deg] of the optimal filter (p95 ~ {P95} sigma); '
          f'latitude {ap.latitude_deg:g} '
          f'deg, gyro bias {ap.gyro_bias_deg_h:g} deg/h (instability {ap.gyro_bias_instability_deg_h:g}), '
          f'ARW {ap.gyro_arw_deg_rt_h:g} deg/sqrt(h), accel bias {ap.accel_bias_ug:g} ug')
    print(f"{'rotations [s]':32s}" + ''.join(f'{x:>9g}s' for x in times))
    for j, sched in enumerate(schedules):
        name = ','.join(f'{v:g}' for v in sched) or 'none'
        print(f'{name:32s}' + ''.join(f'{sl.sigma_at(t, s[:, j], x) / DEG:10.4f}' for x in times))
    print(f"{'closed form: one position':32s}" + ''.join(
        f"{sl.closed_forms(ap, x)['one_position'] / DEG:10.4f}" for x in times))
    print(f"{'closed form: N/(W cos lat rT)':32s}" + ''.join(
        f"{sl.closed_forms(ap, x)['white_noise'] / DEG:10.4f}" for x in times))
    return 0


def plan_main(args) -> int:
    try:
        mp, ap = _params(args)
        times = _times(args.times)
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
