"""``limit``: the optimal linear filter's heading sigma vs time for turn schedules.

    limit                                   # the paper case: one turn at 40 s, and four
    limit --turns 40 --turns 40,200,400,600 --indexing-error-arcmin 1
    limit --params-file config/paper.yaml --latitude-deg 80 --times 60,120,300,900

Prints, per schedule, sigma (and the p95 of a Gaussian error, 1.96 sigma) at the given
times, with and without the turns' servo errors (``core.limit``).

``limit --strapdown`` (and ``plan --strapdown``, which shares its options): the strapdown
covariance limit (``core.strapdown.limit``: the fine filter's model, the optimal filter fed
every interval) for rotation schedules, beside the closed forms of DESIGN.md §8.

    limit --strapdown --params-file config/strapdown_navigation.yaml --rotations 60 --rotations 60,240

A strapdown schedule is the model's: ``rotation_count`` rotations of ``rotation_angle_deg``
(180) at the peak rate ``rotation_rate_deg_s``, the first at ``rotation_time_s``, each
``rotation_period_s`` after the one before, alternately back.
"""
from __future__ import annotations

import argparse
import sys

from ...core import limit
from ...core.params import AlignmentParams
from ...core.schema import ParameterError, load_yaml
from ...core.strapdown import limit as sl
from ...core.strapdown.params import StrapdownAlignmentParams, StrapdownParams
from ...core.units import DEG

P95 = 1.96          # p95 of |error| for a Gaussian error of sigma 1
GRADE = {            # CLI option -> AlignmentParams field (the sensor grade)
    'latitude_deg': 'latitude_deg', 'random_drift_deg_h': 'random_drift_sigma_deg_h',
    'random_drift_mu_per_s': 'random_drift_mu_per_s', 'tilt_noise_rad': 'tilt_sigma_rad',
    'velocity_noise_m_s': 'velocity_sigma_m_s', 'indexing_error_arcmin': 'indexing_error_arcmin',
    'slew_rate_deg_s': 'slew_rate_deg_s', 'azimuth_drift_deg_h': 'azimuth_drift_deg_h',
}


def add_grade_options(ap: argparse.ArgumentParser) -> None:
    """Options shared with ``plan``: a params file and the sensor grade on top of it."""
    ap.add_argument('--params-file', help='ROS params YAML (default: the paper case)')
    for opt in GRADE:
        ap.add_argument('--' + opt.replace('_', '-'), type=float, default=None,
                        help=f'overrides {GRADE[opt]}')
    ap.add_argument('--no-accel-bias', action='store_true', help='accelerometer biases known (not states)')
    ap.add_argument('--cumulative', action='store_true',
                    help='servo errors add up from turn to turn '
                    '(default: each position at nominal + its own)')
    ap.add_argument('--motion-known', action='store_true',
                    help="the simulator's bound below every method: the platform azimuth motion known "
                    "and the start position exact (default: the Kalman filters' model, the azimuth "
                    "drift unknown within azimuth_drift_deg_h and the start position's error as unknown "
                    'as any other)')
    ap.add_argument('--not-parked', action='store_true',
                    help="the vehicle's heading not known to be constant (default: parked, the Kalman "
                    "filters' model, with the vehicle_wander_deg_rt_h of the params file)")
    ap.add_argument('--initial-tilt-deg', type=float, default=0.0,
                    help='initial platform tilt (both axes) the levelling starts from; a turn made while '
                    'it tilts reveals more (sigma then depends on the heading: the RMS over 12 is shown; '
                    'default 0: level, which understates what early turns reveal)')


def limit_options(args) -> dict:
    """The keyword arguments of :func:`core.limit.heading_sigma` the options ask for."""
    tilt = args.initial_tilt_deg * DEG
    return dict(accel_bias=not args.no_accel_bias, cumulative=args.cumulative,
                azimuth_drift=not args.motion_known, start_error=not args.motion_known,
                parked=not (args.not_parked or args.motion_known),
                initial_tilt_rad=(tilt, tilt) if tilt else None)


def params_from(args) -> AlignmentParams:
    values = load_yaml(args.params_file) if args.params_file else {}
    p = AlignmentParams.from_mapping(values, unknown='ignore')
    changes = {field: getattr(args, opt) for opt, field in GRADE.items() if getattr(args, opt) is not None}
    return p.replace(**changes)


def parse_turns(text: str) -> list[float]:
    return [float(v) for v in text.split(',') if v.strip()]


def table(p: AlignmentParams, schedules, times, **kw) -> str:
    head = f"{'turns [s]':28s}" + ''.join(f'{t:>9g}s' for t in times)
    drift = ('known motion, exact start' if not kw.get('azimuth_drift') else
             f"azimuth drift {p.azimuth_drift_deg_h:g} deg/h and the start position's error unknown"
             + (', parked' if kw.get('parked') else ', not parked'))
    lines = [f'heading sigma [deg] of the optimal linear filter (p95 ~ {P95} sigma); '
             f"latitude {p.latitude_deg:g} deg, random drift {p.random_drift_sigma_deg_h:g} deg/h, "
             f"indexing error {p.indexing_error_arcmin:g}', {drift}", head]
    for sched in schedules:
        for indexing in (False, True):
            t, s = limit.sigma_over_headings(p, sched, duration_s=max(times), indexing=indexing, **kw)
            name = (','.join(f'{v:g}' for v in sched) or 'none') + (' +indexing' if indexing else '')
            lines.append(f'{name:28s}' + ''.join(f'{limit.sigma_at(t, s, x) / DEG:10.4f}' for x in times))
    return '\n'.join(lines)


# ---------------------------------------------------------------- the strapdown IMU
def add_strapdown_options(ap: argparse.ArgumentParser, plan: bool = False) -> None:
    """``--strapdown`` (and, for ``limit``, its ``--rotations``)."""
    ap.add_argument('--strapdown', action='store_true',
                    help='the strapdown IMU (a config/strapdown_*.yaml params file) instead of the platform')
    if not plan:
        ap.add_argument('--rotations', action='append',
                        help='strapdown: comma-separated rotation start times [s] (repeatable; "" for none)')


def strapdown_params(args):
    """The strapdown model's and alignment's parameters: the params file's, with ``--latitude-deg``."""
    values = load_yaml(args.params_file) if args.params_file else {}
    if getattr(args, 'latitude_deg', None) is not None:
        values = {**values, 'latitude_deg': args.latitude_deg}
    return (StrapdownParams.from_mapping(values, unknown='ignore'),
            StrapdownAlignmentParams.from_mapping(values, unknown='ignore'))


def strapdown_limit(args) -> int:
    """``limit --strapdown``."""
    try:
        mp, ap = strapdown_params(args)
        times = tuple(parse_turns(args.times))
        default = ','.join(f'{mp.rotation_time_s + j * mp.rotation_period_s:g}'
                           for j in range(mp.rotation_count))
        schedules = [tuple(parse_turns(s)) for s in (args.rotations or [default, ''])]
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


# ---------------------------------------------------------------- the command
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='limit', description=__doc__.splitlines()[0])
    ap.add_argument('--turns', action='append', help='comma-separated turn start times [s] (repeatable)')
    ap.add_argument('--times', default='60,120,300,600,900', help='report times [s]')
    add_grade_options(ap)
    add_strapdown_options(ap)
    args = ap.parse_args(argv)
    if args.strapdown:
        return strapdown_limit(args)
    try:
        p = params_from(args)
        schedules = [parse_turns(s) for s in (args.turns or ['40', '40,200,400,600'])]
        times = parse_turns(args.times)
        print(table(p, schedules, times, **limit_options(args)))
    except (OSError, ParameterError, ValueError) as err:
        print(f'limit: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
