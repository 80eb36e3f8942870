"""The multi-position Kalman schedule: its turns, its accuracy, the honesty of its sigma.

Statistical bounds over 200 runs with random headings and swing phases (fixed seeds);
the 1000-run figures are in bench/bench_accuracy.py.
"""
from pathlib import Path

import numpy as np
import pytest

from gyrocompass_ros.analysis.montecarlo import stats
from gyrocompass_ros.analysis.montecarlo.accuracy import run_study
from gyrocompass_ros.core import limit
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.schema import ParameterError, load_yaml
from gyrocompass_ros.core.units import DEG
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import run_alignment

N_RUNS = 200
MULTI = AlignmentParams(index_count=5, index_period_s=180.0)       # turns at 40, 220, 400, 580, 760 s


@pytest.fixture(scope='module')
def study():
    return run_study(PlatformParams(), {'two': (AlignmentParams(), 'kalman_two_position'),
                                        'multi': (MULTI, 'kalman_two_position')},
                     n=N_RUNS, seed=3, duration_s=900.0, every=10)


def test_multi_position_meets_its_targets_and_its_sigma_is_honest(study):
    """p95 <= 0.1 deg by 2 min (the first turn's), <= 0.055 deg at 15 min; NEES within its
    bounds or below them (sigma on the safe side), never above."""
    lo, hi = stats.nees_bounds(N_RUNS)
    multi = study['multi']
    assert multi.at(120.0)['p95_deg'] <= 0.1
    at_15 = multi.at(900.0)
    assert at_15['p95_deg'] <= 0.055, at_15
    for t in (120.0, 300.0, 600.0, 900.0):
        a = multi.at(t)
        assert a['answered'] == 1.0 and 0.6 <= a['nees'] <= hi, (t, a)
    assert np.mean(np.abs(multi.error[multi.t >= 60.0]) <= 3 * multi.sigma[multi.t >= 60.0]) >= 0.997


def test_later_turns_stop_the_walk_of_the_azimuth_drift(study):
    """With one turn the unknown azimuth drift walks the heading; four more halve the error."""
    two, multi = study['two'].at(900.0), study['multi'].at(900.0)
    assert multi['rms_deg'] < 0.6 * two['rms_deg']
    assert study['two'].at(120.0)['rms_deg'] == pytest.approx(study['multi'].at(120.0)['rms_deg'], rel=1e-9)


@pytest.mark.parametrize('label', ['two', 'multi'])
def test_rms_is_within_1_3_of_the_scenarios_limit(study, label):
    """The optimal linear filter of the Kalman filters' model (the azimuth drift and the start
    position's error unknown, the turns made while the platform levels) against the achieved
    RMS.  The vehicle parked (the filters' model), its limit averages the swing out perfectly:
    the filter is within 1.2x of it once its windows have measured the swing's residual (10 and
    15 min); before that it has the turning model's accuracy, within 1.3x of the limit of a
    vehicle not known to be parked.  Below a limit by at most what the simulator's exact start
    position gives."""
    p = MULTI if label == 'multi' else AlignmentParams()
    overrides = {'index_count': p.index_count, 'index_period_s': p.index_period_s}
    parked = limit.scenario_sigma(overrides, p.index_times_s, 900.0)
    free = limit.scenario_sigma(overrides, p.index_times_s, 900.0, parked=False)
    for at in (120.0, 300.0, 600.0, 900.0):
        rms = study[label].at(at)['rms_deg'] * DEG
        assert rms <= 1.3 * limit.sigma_at(*free, at), at
        assert rms >= 0.75 * limit.sigma_at(*parked, at), at
        if at >= 600.0:
            assert rms <= 1.2 * limit.sigma_at(*parked, at), at


def test_each_turn_comes_a_period_after_the_last_one_started():
    """The schedule asks for every turn once; a late turn delays those after it."""
    p = AlignmentParams(index_count=3, index_period_s=60.0, index_time_s=20.0)
    model = PlatformModel([PlatformParams()])
    est = make_estimator(p, 1)
    asked, pending = [], None
    for k in range(int(300 / p.step_s)):
        s = model.sample()
        est.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
        if est.wants_index():
            asked.append(s.t)
            pending = s.t + (15.0 if len(asked) == 2 else 0.0)   # the second turn is made 15 s late
        if pending is not None and s.t >= pending - 1e-9:
            model.command_index()
            pending = None
        model.step()
    assert asked[0] == pytest.approx(20.0)
    assert asked[1] == pytest.approx(80.0)
    assert asked[2] == pytest.approx(80.0 + 15.0 + 60.0)     # a period after the late turn began
    assert est.turns == 3 and len(asked) == 3


def test_turns_too_close_together_are_refused():
    with pytest.raises(ParameterError, match='index_period_s'):
        AlignmentParams(index_count=2, index_period_s=18.0)       # a turn lasts 18 s at 10 deg/s
    AlignmentParams(index_count=2, index_period_s=18.5)
    AlignmentParams(index_count=1, index_period_s=1.0)            # one turn: the period is unused


def test_every_turn_improves_the_heading_sigma():
    """One run: sigma just after each turn (once the filter has absorbed it) is below sigma
    just before it."""
    p = AlignmentParams(index_count=4, index_period_s=200.0)
    tr, _ = run_alignment(PlatformModel([PlatformParams()]), make_estimator(p, 1), 900.0)
    for t_turn in p.index_times_s[1:]:
        before = tr.sigma[np.argmin(np.abs(tr.t - (t_turn - 1.0))), 0]
        after = tr.sigma[np.argmin(np.abs(tr.t - (t_turn + 60.0))), 0]
        assert after < before, (t_turn, before / DEG, after / DEG)


def test_the_multi_position_params_file_is_this_schedule():
    values = load_yaml(Path(__file__).resolve().parents[2] / 'config' / 'multi_position.yaml', 'alignment')
    p = AlignmentParams.from_mapping(values)
    assert p.index_times_s == MULTI.index_times_s == [40.0, 220.0, 400.0, 580.0, 760.0]
    assert set(values) == {'method', 'index_time_s', 'index_count', 'index_period_s'}
