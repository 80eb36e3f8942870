"""``limit`` and ``plan``: the tables they print and their exit status."""
import re

from gyrocompass_ros.analysis import limit_cli, plan_cli
from gyrocompass_ros.core import limit
from gyrocompass_ros.core.params import AlignmentParams
from gyrocompass_ros.core.units import DEG


def test_limit_prints_sigma_with_and_without_indexing(capsys):
    assert limit_cli.main(['--turns', '40', '--times', '120,300']) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0] + (' idx' if '+indexing' in line else ''): line for line in out.splitlines()[2:]}
    want = limit.sigma_at(*limit.heading_sigma(AlignmentParams(), [40.0], 300.0), 300.0) / DEG
    assert f'{want:.4f}' in rows['40 idx']
    assert limit_cli.main(['--turns', '40,45']) == 2                      # overlapping turns


def test_plan_finds_a_schedule_that_reaches_the_accuracy(capsys):
    args = ['--accuracy-deg', '0.06', '--horizon-s', '200', '--max-turns', '2', '--grid-s', '40',
            '--times', '100,200']
    assert plan_cli.main(args) == 0
    out = capsys.readouterr().out
    m = re.search(r'fastest: turns at ([\d., ]+) s -> p95 <= 0.06 deg from ([\d.]+) s', out)
    assert m, out
    turns = [float(v) for v in m.group(1).split(',')]
    t_reach = float(m.group(2))
    t, s = limit.heading_sigma(AlignmentParams(), turns, 200.0)
    assert 1.96 * limit.sigma_at(t, s, t_reach) <= 0.06 * DEG * (1 + 1e-9)
    # unreachable: exit 1 and the most accurate schedule's p95
    assert plan_cli.main(['--accuracy-deg', '0.001', '--horizon-s', '120', '--max-turns', '1',
                          '--grid-s', '40']) == 1
    assert 'not reachable' in capsys.readouterr().out
