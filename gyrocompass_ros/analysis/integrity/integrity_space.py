"""Integrity over the parameter space: points drawn from the schema's own ranges.

The stress matrix (:mod:`.integrity`) holds cases someone chose; this module draws them.
:func:`points` is a Hypothesis strategy of :class:`~.integrity.Case` objects: every
platform and alignment parameter the guarantee speaks about, drawn within the range
its schema field declares (``min``/``max``), the alignment told the platform's values
or told them wrong, and one input fault.  :func:`check` runs a point for every method
and returns what a consumer of ``alignment/heading`` would call misleading (a published
heading more than 4 of its own sigmas off).  ``test/analysis/test_integrity_space.py``
runs a bounded search in CI; ``bench/integrity_search.py`` runs it wide.

Where the search is narrower than the schema it says so in :data:`DOMAIN` and why (the
README's "Integrity" section lists it): those are the edges of the guarantee.  One more
edge joins two parameters: the estimators tell a 180 deg turn from the vehicle swing and
from the hold loop's pull-in of an initial azimuth error by the gimbal rate (above half
the slew rate), so the search keeps the swing's rate and the pull-in's below
:data:`SEPARABLE` of the slew rate (a faster swing is taken for a turn: open cases),
and the levelling loop's damping ratio ``k_n / (2 sqrt(k_u g R))`` within :data:`DAMPING`
(a loop that rings at 0.05: an open case).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import strategies as st

from ...core.params import AlignmentParams, PlatformParams
from ...core.units import EARTH_RADIUS, GRAVITY
from .integrity import Case, run_case

# the methods the guarantee covers: the two that align.  The one-position methods are for
# comparison (their sigma rests on the told east-drift prior): single gyrocompassing is blind
# to a levelling transient that has not settled (150 deg off at a sigma of 0.08 deg, a slow
# loop at a turning point of its swing), the one-position filter to a tilted slow loop (an
# open case in the tests)
METHODS = ('kalman_two_position', 'double')
FAULTS = ('', 'gap1', 'gap3', 'drop5', 'outlier', 'duplicate', 'frame', 'huge', 'start_turned',
          'restart_after_turn', 'gap_turn_start', 'forged', 'forged_tilt', 'forged_future', 'gimbal_frame')


# the largest swing rate and hold-loop rate, as a share of the slew rate, the search draws
SEPARABLE = 0.25
# the levelling loop's damping ratios it draws (below, a ringing loop: an open case)
DAMPING = (0.2, 2.0)


def _schema_range(schema, name: str) -> tuple[float, float]:
    meta = schema.field_map()[name].metadata
    lo, hi = float(meta['min']), float(meta['max'])
    # an open bound is not a value: step inside it
    if meta.get('min_open'):
        lo = np.nextafter(lo, hi) if lo != 0.0 else min(1e-9 * (hi - lo), 1e-6)
    if meta.get('max_open'):
        hi = np.nextafter(hi, lo)
    return lo, hi


# name -> (low, high) narrower than the schema's, and why; every other drawn field spans
# its schema range
DOMAIN = {
    'latitude_deg': ((-80.0, 80.0), 'beyond 80 deg the horizontal Earth rate is under a sixth of '
                     "its value: every method is honestly 'not aligned' there"),
    'step_s': ((0.25, 1.0), 'read-only in the nodes; the filters are validated at 0.25-1 s '
                            '(a 1 ms step is 900k samples a run)'),
    'k_u': ((50.0, 1000.0), "the levelling loop's gain: outside it the paper's loop is not "
                            'the stable, damped loop eq. 1 describes at these steps'),
    'k_n_m_s': ((2e4, 1e6), 'as k_u'),
    'random_drift_mu_per_s': ((1e-4, 1.0), 'a correlation time of 1 s to 3 h'),
    'slew_rate_deg_s': ((5.0, 90.0), 'a turn is told from the hold loop and the swing by its rate (half '
                        'the slew): a slower slew blurs into the pull-in of an initial azimuth error '
                        '(an open case in the tests)'),
    'azimuth_stabilisation_tau_s': ((5.0, 600.0), 'the hold loop of a platform that follows a vehicle'),
    'swing_period_s': ((0.15, 600.0), 'a swing of 0.15 s to 10 min'),
    'gimbal_noise_arcmin': ((0.0, 10.0), 'an angle sensor of 10 arcmin noise and better'),
    'tilt_noise_rad': ((0.0, 1e-4), ''),
    'velocity_noise_m_s': ((0.0, 10.0), ''),
    'random_drift_sigma_deg_h': ((0.0, 1.0), ''),
    'drift_z_deg_h': ((-10.0, 10.0), 'an uncompensated azimuth drift up to 10 deg/h'),
    'indexing_error_arcmin': ((0.0, 60.0), ''),
    'swing_amplitude_deg': ((0.0, 45.0), ''),
    'parked_window_s': ((5.0, 600.0), "the parked model's windows: 5 s to the search's 10-min runs"),
}


def case_from_name(name: str) -> tuple[str, Case]:
    """The point a :func:`points` name describes (``'method: k=v, ...'``), to keep a found
    failure as a regression case by pasting its name."""
    import ast
    method, _, rest = name.partition(': ')
    plat, align, fault = {}, {}, ''
    for item in rest.split(', '):
        k, _, v = item.partition('=')
        value = ast.literal_eval(v)
        if k == 'fault':
            fault = value
        elif k.startswith('align.'):
            align[k[len('align.'):]] = value
        else:
            plat[k] = value
    return method, Case(name, plat, align, fault)


def _range(name: str) -> tuple[float, float]:
    if name in DOMAIN:
        return DOMAIN[name][0]
    schema = PlatformParams if name in PlatformParams.field_map() else AlignmentParams
    return _schema_range(schema, name)


def _uniform(name: str):
    lo, hi = _range(name)
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _log_uniform(name: str, floor: float, zero: bool = True):
    """Magnitudes over decades (noise, drifts, periods): a uniform draw would sit at the top;
    0 too where the range holds it and ``zero``."""
    lo, hi = _range(name)
    lo = max(lo, floor)
    decades = st.floats(np.log10(lo), np.log10(hi)).map(lambda e: float(10.0 ** e))
    return st.one_of(st.just(0.0) if _range(name)[0] <= 0.0 and zero else st.just(lo), decades)


@st.composite
def points(draw, methods=METHODS):
    """A point of the parameter space: a :class:`Case` and the method to run it with."""
    method = draw(st.sampled_from(methods))
    plat = {
        'latitude_deg': draw(_uniform('latitude_deg')),
        'initial_tilt_x_deg': draw(_uniform('initial_tilt_x_deg')),
        'initial_tilt_y_deg': draw(_uniform('initial_tilt_y_deg')),
        'initial_azimuth_error_deg': draw(_uniform('initial_azimuth_error_deg')),
        'drift_x_deg_h': draw(_uniform('drift_x_deg_h')) * draw(st.sampled_from((0.03, 0.1, 1.0))),
        'drift_y_deg_h': draw(_uniform('drift_y_deg_h')) * draw(st.sampled_from((0.03, 0.1, 1.0))),
        'drift_z_deg_h': draw(_log_uniform('drift_z_deg_h', 1e-3)) * draw(st.sampled_from((-1.0, 1.0))),
        'random_drift_sigma_deg_h': draw(_log_uniform('random_drift_sigma_deg_h', 1e-4)),
        'random_drift_mu_per_s': draw(_log_uniform('random_drift_mu_per_s', 1e-4)),
        'accel_bias_g': draw(_log_uniform('accel_bias_g', 1e-7)) * draw(st.sampled_from((-1.0, 1.0))),
        'k_u': draw(_log_uniform('k_u', 50.0)),
        # the positional gain by the loop's damping ratio k_n / (2 sqrt(k_u g R)) (the paper's: 0.8)
        'zeta': draw(st.floats(*DAMPING)),
        # readings with noise: noise-free ones leave the linearised models' own errors
        # uncovered (sigma 0.005 deg, error 0.08 deg: an open case)
        'tilt_noise_rad': draw(_log_uniform('tilt_noise_rad', 1e-7, zero=False)),
        'velocity_noise_m_s': draw(_log_uniform('velocity_noise_m_s', 1e-2, zero=False)),
        'gimbal_noise_arcmin': draw(_log_uniform('gimbal_noise_arcmin', 1e-2, zero=False)),
        'swing_amplitude_deg': draw(_log_uniform('swing_amplitude_deg', 1e-2)),
        'swing_period_s': draw(_log_uniform('swing_period_s', 0.15)),
        'azimuth_stabilisation_tau_s': draw(_log_uniform('azimuth_stabilisation_tau_s', 5.0)),
        'azimuth_free': draw(st.sampled_from((False, False, False, True))),
        'indexing_error_arcmin': draw(_uniform('indexing_error_arcmin')),
        'slew_rate_deg_s': draw(_log_uniform('slew_rate_deg_s', 5.0)),
        'step_s': draw(st.sampled_from((0.25, 0.5, 1.0))),
    }
    # a vehicle that is not parked: a scripted heading change, a quarter of the points
    if draw(st.sampled_from((False, False, False, True))):
        plat.update(heading_change_deg=draw(_uniform('heading_change_deg')),
                    heading_change_time_s=draw(st.floats(0.0, 600.0)),
                    heading_change_rate_deg_s=draw(_log_uniform('heading_change_rate_deg_s', 1e-2,
                                                                zero=False)))
    plat['k_n_m_s'] = float(np.clip(2.0 * plat.pop('zeta') * np.sqrt(plat['k_u'] * GRAVITY * EARTH_RADIUS),
                                    *_range('k_n_m_s')))
    # a turn is told from the swing and from the hold loop by the gimbal rate (half the slew
    # rate): the guarantee holds where both stay below a quarter of it (SEPARABLE)
    limit = SEPARABLE * plat['slew_rate_deg_s']
    plat['swing_amplitude_deg'] = min(plat['swing_amplitude_deg'],
                                      limit * plat['swing_period_s'] / (2 * np.pi))
    plat['initial_azimuth_error_deg'] = float(np.clip(plat['initial_azimuth_error_deg'],
                                                      -limit * plat['azimuth_stabilisation_tau_s'],
                                                      limit * plat['azimuth_stabilisation_tau_s']))
    # what the alignment is told: the platform's own values (shared names reach it), its
    # priors covering the platform's systematic errors -- or, told wrong, not covering them
    told_right = draw(st.booleans())
    worst_drift = max(abs(plat['drift_x_deg_h']), abs(plat['drift_y_deg_h']), 0.01)
    cover = draw(st.floats(1.0, 3.0)) if told_right else draw(st.floats(0.3, 1.0))
    align = {
        'drift_prior_deg_h': worst_drift * cover,
        'accel_bias_prior_g': max(abs(plat['accel_bias_g']) * cover, 1e-7),
        # the azimuth drift told as it is: told wrong it is an open case (issue 19 class 4)
        'drift_z_deg_h': plat['drift_z_deg_h'],
        'index_time_s': draw(st.floats(20.0, 300.0)),
        'index_count': draw(st.sampled_from((1, 1, 2, 5))),
        # a turn takes 180 / slew s; the next cannot start before it ends (the schema checks)
        'index_period_s': 180.0 / plat['slew_rate_deg_s'] + plat['step_s'] + draw(st.floats(30.0, 300.0)),
        # the parked model: its wander (0: parked) and its windows
        'vehicle_wander_deg_rt_h': draw(_log_uniform('vehicle_wander_deg_rt_h', 1e-3)),
        'parked_window_s': draw(_log_uniform('parked_window_s', 5.0, zero=False)),
    }
    if method == 'double':
        # double's fit takes the Earth rate as fixed in platform axes: an initial azimuth
        # error that the loop pulls in misleads it (issue 19 class 3, an open case)
        plat['initial_azimuth_error_deg'] = 0.0
        first = draw(st.floats(120.0, 540.0))
        align.update(position1_time_s=first, position2_time_s=draw(st.floats(120.0, 880.0 - first)),
                     window_s=draw(st.floats(10.0, 60.0)),
                     double_estimate=draw(st.sampled_from(('fit', 'window'))))
    fault = draw(st.sampled_from(FAULTS))
    items = [*plat.items(), *((f'align.{k}', v) for k, v in align.items())]
    name = f'{method}: ' + ', '.join(f'{k}={v!r}' for k, v in items)
    name += f', fault={fault!r}' if fault else ''
    return method, Case(name, plat, align, fault)


@dataclass
class PointResult:
    method: str
    case: Case
    misleading: int
    runs: int
    worst_ratio: float          # the largest |error| / sigma of a published heading
    worst: tuple                # (t [s], error [deg], sigma [deg])


def check(method: str, case: Case, n_runs: int = 8, duration_s: float = 600.0, seed: int = 5) -> PointResult:
    """Run a point: how many of ``n_runs`` runs publish a misleading heading."""
    r = run_case(case, n_runs=n_runs, duration_s=duration_s, seed=seed, method=method)
    t, e, s = r.worst
    ratio = abs(e) / s if s > 0 else float('inf')
    return PointResult(method, case, r.misleading, n_runs, ratio, r.worst)
