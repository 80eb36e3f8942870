"""``analyze`` on a bag of a parked strapdown IMU (sensor_msgs/Imu, as a driver records it), its
``--json``, the Allan deviation's implied grade, and ``--json`` for the platform case."""
import json
from pathlib import Path

import numpy as np
import pytest

from gyrocompass_ros.analysis.cli import analyze
from gyrocompass_ros.analysis.replay.strapdown_analyze import allan, read_imu, write_model_bag
from gyrocompass_ros.bag import BagWriter
from gyrocompass_ros.bag.reader import BagReader
from gyrocompass_ros.core.schema import load_yaml
from gyrocompass_ros.core.strapdown.params import StrapdownParams

REPO = Path(__file__).resolve().parents[2]
QUIET = dict(sway_roll_deg=0.0, sway_pitch_deg=0.0, sway_yaw_deg=0.0, gust_sigma_deg=0.0)


def grade(name, **over):
    return StrapdownParams.from_mapping(dict(load_yaml(REPO / 'config' / f'strapdown_{name}.yaml'), **over),
                                        unknown='ignore')


@pytest.fixture(scope='module')
def imu_bag(tmp_path_factory):
    return write_model_bag(tmp_path_factory.mktemp('imu') / 'parked', grade('navigation', seed=4), 130.0)


def test_json_gives_every_strapdown_method_within_its_sigma(imu_bag, capsys):
    assert analyze.main([str(imu_bag), '--latitude-deg', '45', '--json', '--no-plots']) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc['imu_topic'] == '/imu/data' and doc['readings'] == 13001
    assert doc['rate_hz'] == pytest.approx(100.0)
    assert set(doc['methods']) == {'strapdown_coarse', 'strapdown_kalman'}
    for m, r in doc['methods'].items():
        assert {'heading_deg', 'sigma_deg', 'aligned'} <= set(r)
        assert abs(r['error_deg']) <= 4 * r['sigma_deg'], m
    assert doc['methods']['strapdown_kalman']['aligned'] and not doc['methods']['strapdown_coarse']['aligned']
    assert doc['methods']['strapdown_kalman']['sigma_deg'] < 0.1


def test_latitude_is_required_and_several_imu_topics_need_a_choice(imu_bag, tmp_path, capsys):
    assert analyze.main([str(imu_bag), '--no-plots']) == 2
    assert '--latitude-deg is required' in capsys.readouterr().err
    two = tmp_path / 'two'
    with BagReader(imu_bag) as reader, BagWriter(two) as writer:
        for name in ('/imu/data', '/imu2/data'):
            writer.add_topic(name, 'sensor_msgs/msg/Imu')
        for m in reader.messages(['/imu/data']):
            for name in ('/imu/data', '/imu2/data'):
                writer.write(name, m.timestamp_ns, m.rawdata)
    assert analyze.main([str(two), '--latitude-deg', '45', '--json']) == 1
    assert 'choose one with --imu-topic' in capsys.readouterr().err
    assert analyze.main([str(two), '--latitude-deg', '45', '--imu-topic', '/imu2/data', '--json',
                         '--no-plots']) == 0
    assert json.loads(capsys.readouterr().out)['imu_topic'] == '/imu2/data'


@pytest.mark.parametrize('name', ['navigation', 'tactical'])
def test_allan_deviation_finds_the_noise_and_the_grade(name, tmp_path):
    p = grade(name, rotation_count=0, **QUIET)
    rec = read_imu(write_model_bag(tmp_path / name, p, 200.0, truth=False))
    fig = allan(rec)['figures']
    assert fig['gyro_arw_deg_rt_h'] == pytest.approx(p.gyro_arw_deg_rt_h, rel=0.1)
    assert fig['accel_vrw_m_s_rt_h'] == pytest.approx(p.accel_vrw_m_s_rt_h, rel=0.1)
    assert fig['grade'] == name and fig['bias_instability_is_bound']


def test_the_plot_is_written(imu_bag, tmp_path, capsys):
    assert analyze.main([str(imu_bag), '--latitude-deg', '45', '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'strapdown_kalman' in out and 'Allan deviation' in out
    assert (tmp_path / 'allan_deviation.png').stat().st_size > 10_000


def test_platform_bags_print_json_too(capsys):
    assert analyze.main([str(REPO / 'bags' / 'paper_two_position'), '--json', '--no-plots',
                         '--method', 'kalman_two_position', 'double']) == 0
    doc = json.loads(capsys.readouterr().out)
    r = doc['methods']['kalman_two_position']
    assert r['aligned'] and abs(r['error_deg']) <= 4 * r['sigma_deg']
    assert set(doc['methods']) >= {'double', 'kalman_two_position'}
    assert np.isfinite(doc['methods']['double']['heading_deg'])
