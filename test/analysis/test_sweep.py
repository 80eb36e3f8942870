"""Sweep grids: expansion, validation (one clear line, exit 1), and a small sweep end to end."""
import json

import pytest

from gyrocompass_ros.analysis.cli import montecarlo
from gyrocompass_ros.analysis.montecarlo import study
from gyrocompass_ros.analysis.montecarlo.sweep import SweepError, expand_grid, parse_sweep
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams


def test_lists_and_inclusive_ranges():
    assert parse_sweep('latitude_deg=0:80:10') == ('latitude_deg', [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0,
                                                                    70.0, 80.0])
    assert parse_sweep('random_drift_sigma_deg_h=0.001,0.01, 0.1')[1] == [0.001, 0.01, 0.1]
    assert parse_sweep('index_time_s=0.1:0.3:0.1')[1] == [0.1, 0.2, 0.3]      # no 0.30000000000000004
    assert parse_sweep('kalman_variant=consistent,paper')[1] == ['consistent', 'paper']


def test_grid_is_the_product_and_shared_names_set_both_schemas():
    names, points = expand_grid(['latitude_deg=0,45', 'index_time_s=20,40,60'], {'drift_x_deg_h': 1.0})
    assert names == ['latitude_deg', 'index_time_s']
    assert [(p['latitude_deg'], p['index_time_s']) for p in points] == [
        (0.0, 20.0), (0.0, 40.0), (0.0, 60.0), (45.0, 20.0), (45.0, 40.0), (45.0, 60.0)]
    assert all(p['drift_x_deg_h'] == 1.0 for p in points)
    p = points[4]
    assert (PlatformParams.from_mapping(p, unknown='ignore').latitude_deg
            == AlignmentParams.from_mapping(p, unknown='ignore').latitude_deg == 45.0)
    assert AlignmentParams.from_mapping(p, unknown='ignore').index_time_s == 40.0


@pytest.mark.parametrize('spec, words', [
    ('latitud_deg=10,20', ['latitud_deg', 'unknown']),
    ('latitude_deg=10,95', ['latitude_deg=95', 'must be <']),
    ('latitude_deg=10,abc', ['abc', 'not a number']),
    ('latitude_deg=10:0:5', ['STEP > 0']),
    ('latitude_deg=1:2', ['START:STOP:STEP']),
    ('latitude_deg', ['NAME=V1']),
    ('seed=1,2', ['cannot be swept']),
    ('vehicle_heading_deg=0,90', ['drawn per run']),
    ('kalman_variant=consistent,magic', ['must be one of']),
    ('latitude_deg=10,10', ['repeated']),
])
def test_bad_sweep_is_one_line_and_exit_1(spec, words, capsys, tmp_path):
    with pytest.raises(SweepError):
        expand_grid([spec])
    assert montecarlo.main(['-n', '2', '--sweep', spec, '--out', str(tmp_path / 'x'), '--no-progress']) == 1
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('montecarlo: ')
    for w in words:
        assert w in err
    assert not (tmp_path / 'x').exists()          # refused before anything ran


def test_swept_twice_is_refused():
    with pytest.raises(SweepError, match='swept twice'):
        expand_grid(['latitude_deg=0,10', 'latitude_deg=20'])


def test_small_sweep_writes_tidy_table_and_plots(tmp_path, capsys):
    out = tmp_path / 'sw'
    calls = []

    def limit(params, method, t):
        calls.append((params['latitude_deg'], method, t))
        return 0.05 if method == 'kalman_two_position' else None
    summary = study.run(4, ['kalman_two_position', 'single'], 120.0, 3, 2, 20,
                             {'position1_time_s': 60.0, 'window_s': 10.0}, out,
                             sweep=['latitude_deg=10,50'], limit=limit, report_times=(60.0, 120.0))
    table = (out / 'table.csv').read_text().splitlines()
    assert table[0].startswith('latitude_deg,method,t_s,runs,p50_deg,p95_deg')
    assert len(table) == 1 + 2 * 2 * 2                     # points x methods x report times
    assert {row.split(',')[0] for row in table[1:]} == {'10', '50'}
    assert (10.0, 'single', 120.0) in calls
    assert [p['params'] for p in summary['points']] == [{'latitude_deg': 10.0}, {'latitude_deg': 50.0}]
    # higher latitude, smaller horizontal Earth rate: the one-position error is larger
    s10, s50 = (p['methods']['single']['at']['120']['p50_deg'] for p in summary['points'])
    assert s50 > s10
    import pyarrow.parquet as pq
    t = pq.read_table(out / 'table.parquet')
    assert t.num_rows == 8 and 'latitude_deg' in t.column_names and 'limit_sigma_deg' in t.column_names
    for name in ('p95_vs_latitude_deg.png', 'time_to_aligned_vs_latitude_deg.png'):
        assert (out / name).stat().st_size > 10_000
    assert json.loads((out / 'summary.json').read_text())['swept'] == ['latitude_deg']
