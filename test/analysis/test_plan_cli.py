"""``limit`` and ``plan``: the tables they print and their exit status."""
import re

import numpy as np

from gyrocompass_ros.analysis.cli import limit as limit_cli, plan as plan_cli
from gyrocompass_ros.core import limit
from gyrocompass_ros.core.params import AlignmentParams
from gyrocompass_ros.core.units import DEG


def _rows(out):
    return {line.split()[0] + (' idx' if '+indexing' in line else ''): line for line in out.splitlines()[2:]}


def test_limit_prints_sigma_with_and_without_indexing(capsys):
    """By default the azimuth drift is unknown (the filters' model); --motion-known drops it."""
    for extra, kw in (([], dict(azimuth_drift=True, start_error=True, parked=True)),
                      (['--not-parked'], dict(azimuth_drift=True, start_error=True)),
                      (['--motion-known'], {})):
        assert limit_cli.main(['--turns', '40', '--times', '120,300'] + extra) == 0
        want = limit.sigma_at(*limit.heading_sigma(AlignmentParams(), [40.0], 300.0, **kw), 300.0) / DEG
        assert f'{want:.4f}' in _rows(capsys.readouterr().out)['40 idx']
    assert limit_cli.main(['--turns', '40,45']) == 2                      # overlapping turns


def test_limit_with_a_tilted_start_is_the_rms_over_headings(capsys):
    assert limit_cli.main(['--turns', '40', '--times', '300', '--initial-tilt-deg', '2']) == 0
    t, s = limit.sigma_over_headings(AlignmentParams(), [40.0], 300.0, azimuth_drift=True, start_error=True,
                                     initial_tilt_rad=(2 * DEG, 2 * DEG), parked=True)
    assert f'{limit.sigma_at(t, s, 300.0) / DEG:.4f}' in _rows(capsys.readouterr().out)['40 idx']


def test_plan_finds_a_schedule_that_reaches_the_accuracy(capsys):
    args = ['--accuracy-deg', '0.06', '--horizon-s', '200', '--max-turns', '2', '--grid-s', '40',
            '--times', '100,200']
    assert plan_cli.main(args) == 0
    out = capsys.readouterr().out
    m = re.search(r'fastest: turns at ([\d., ]+) s -> p95 <= 0.06 deg from ([\d.]+) s', out)
    assert m, out
    turns = [float(v) for v in m.group(1).split(',')]
    t_reach = float(m.group(2))
    t, s = limit.heading_sigma(AlignmentParams(), turns, 200.0, azimuth_drift=True, start_error=True,
                               parked=True)
    k = int(np.argmin(np.abs(t - t_reach)))
    assert 1.96 * s[k] <= 0.06 * DEG * (1 + 1e-9) and np.all(1.96 * s[:k] > 0.06 * DEG)   # first reached then
    # the schedule is one the filter runs: the parameters that give it are printed
    m = re.search(r'set: method kalman_two_position, index_time_s ([\d.]+), index_count (\d+)'
                  r'(?:, index_period_s ([\d.]+))?', out)
    assert m, out
    period = float(m.group(3) or 0.0)
    p = AlignmentParams(index_time_s=float(m.group(1)), index_count=int(m.group(2)),
                        index_period_s=period or 180.0)
    assert p.index_times_s == turns
    # unreachable: exit 1 and the most accurate schedule's p95
    assert plan_cli.main(['--accuracy-deg', '0.001', '--horizon-s', '120', '--max-turns', '1',
                          '--grid-s', '40']) == 1
    assert 'not reachable' in capsys.readouterr().out
