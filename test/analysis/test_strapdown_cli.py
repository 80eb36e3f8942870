"""``limit --strapdown``, ``plan --strapdown`` and ``montecarlo`` with the strapdown methods."""
import json
from pathlib import Path

import pytest

from gyrocompass_ros.analysis.cli import limit, montecarlo, plan

REPO = Path(__file__).resolve().parents[2]
NAV = str(REPO / 'config' / 'strapdown_navigation.yaml')
TAC = str(REPO / 'config' / 'strapdown_tactical.yaml')


def test_limit_prints_the_schedules_beside_the_closed_forms(capsys):
    assert limit.main(['--strapdown', '--params-file', NAV, '--rotations', '60', '--rotations', '',
                           '--times', '300,900']) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line[:32].strip(): [float(v) for v in line[32:].split()] for line in lines
            if line[:1].isdigit() or line.startswith(('none', 'closed'))}
    assert rows['60'][1] < rows['none'][1]                       # the rotation separates the bias
    assert rows['none'][1] > rows['closed form: one position'][1]
    assert rows['60'][1] >= rows['closed form: N/(W cos lat rT)'][1]
    assert rows['closed form: one position'][0] == pytest.approx(0.0275, abs=2e-4)


def test_plan_finds_a_schedule_and_says_when_none_will_do(capsys):
    assert plan.main(['--strapdown', '--params-file', TAC, '--accuracy-deg', '8', '--max-turns', '1',
                          '--grid-s', '100', '--horizon-s', '400']) == 0
    out = capsys.readouterr().out
    assert 'reached at' in out and 'rotation_count: 1' in out
    assert plan.main(['--strapdown', '--params-file', TAC, '--accuracy-deg', '0.05', '--max-turns', '1',
                          '--grid-s', '100', '--horizon-s', '400']) == 1
    assert 'not reachable' in capsys.readouterr().out


def test_montecarlo_runs_the_strapdown_methods_on_the_same_engines(tmp_path, capsys):
    out = tmp_path / 'mc'
    assert montecarlo.main(['-n', '6', '--methods', 'strapdown_coarse,strapdown_kalman', '--params-file', NAV,
                            '--duration', '120', '--at', '60,120', '--chunk', '3', '--workers', '1', '--out',
                            str(out), '--no-plots', '--no-progress', '--limit',
                            'gyrocompass_ros.core.strapdown.limit:scenario_limit']) == 0
    summary = json.loads((out / 'summary.json').read_text())
    kal = summary['methods']['strapdown_kalman']['at']['120']
    assert summary['methods']['strapdown_kalman']['runs'] == 6 and kal['nees'] is not None
    assert kal['limit_sigma_deg'] == pytest.approx(0.0772, rel=0.05)
    assert summary['methods']['strapdown_coarse']['at']['120']['limit_sigma_deg'] is None
