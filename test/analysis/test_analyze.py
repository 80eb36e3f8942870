"""``analyze``: the estimators over recorded bags, its report, CSV, plots and bad input.

The sample bags in ``bags/`` were recorded over DDS with the simulator, the alignment
node and the recorder (``scripts/make_sample_bags.py``); analysing them is
deterministic, so the numbers below (also in ``bags/README.md``) must come back to
rounding.  If the core estimators change on purpose, these numbers and the bags'
live alignment output change with them: regenerate the bags and update both.
"""
import dataclasses
import math
import os
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from gyrocompass_ros.analysis.cli import analyze
from gyrocompass_ros.analysis.replay.analyze import LIVE_LABEL, run_methods
from gyrocompass_ros.analysis.replay.bag_replay import (BagStreams, bag_schedule, live_trace, read_streams,
                                                 run_over_samples, turns)
from gyrocompass_ros.bag import BagError, BagWriter
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import METHODS, AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import run_alignment
from gyrocompass_ros.core.rep103 import heading_to_quaternion
from gyrocompass_ros.core.units import DEG

REPO = Path(__file__).resolve().parents[2]
BAGS = REPO / 'bags'
P = AlignmentParams()
STORE = get_typestore(Stores.ROS2_JAZZY)

# bag -> method -> (error deg, sigma deg, |error| <= 0.1 deg from [s], sigma <= 0.1 deg from [s],
#                   drift x, drift y [deg/h]); nan: never / no estimate
STORED = {
    'paper_double': {
        'double': (0.010273, 0.033641, 899.5, 899.5, 2.995149, 3.007041),
        'kalman_two_position': (0.018191, 0.031841, 555.5, 554.0, 2.995387, 3.004875),
        'kalman_consistent': (32.540866, 24.317337, math.nan, math.nan, 0.928953, -0.481946),
        'single': (32.391515, 21.748718, math.nan, math.nan, math.nan, math.nan),
    },
    'paper_two_position': {
        'kalman_two_position': (0.066765, 0.037592, 59.0, 60.5, 3.015088, 3.008344),
        'double': (0.040812, 0.040415, 300.0, 300.0, 3.008316, 3.013643),
        'kalman_consistent': (32.449586, 24.013116, math.nan, math.nan, 0.937804, -0.489825),
    },
    'heading250_two_position': {
        'kalman_two_position': (0.046659, 0.043905, 60.0, 60.5, 3.014403, 3.005554),
        'kalman_consistent': (-34.026501, 27.105839, math.nan, math.nan, -0.550274, 0.758799),
    },
}
ANGLE_TOL = 2e-6        # deg and deg/h: the stored numbers have 6 decimals
LIVE_TOL_RAD = 1e-9     # offline vs the live node: same samples, same code


@pytest.fixture(scope='module')
def sample_results():
    """Every method over every sample bag (about 1 s in all)."""
    out = {}
    for name in STORED:
        streams = read_streams(BAGS / name)
        out[name] = streams, {r.label: r for r in run_methods(streams, P, METHODS)}
    return out


def close(a, b, tol):
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol


@pytest.mark.parametrize('bag', list(STORED))
def test_sample_bags_reproduce_the_stored_numbers(sample_results, bag):
    streams, results = sample_results[bag]
    for label, (error, sigma, t_bound, t_aligned, dx, dy) in STORED[bag].items():
        f = results[label].final()
        got = (f['error_deg'], f['sigma_deg'], f['time_to_bound_s'], f['time_aligned_s'],
               f['drift_x_deg_h'], f['drift_y_deg_h'])
        want = (error, sigma, t_bound, t_aligned, dx, dy)
        assert all(close(g, w, ANGLE_TOL) for g, w in zip(got, want)), f'{bag} {label}: {got} != {want}'


def test_sample_bags_hold_the_recorded_scenarios(sample_results):
    """One sample per 0.5 s step, the turn the live alignment commanded, truth and live output."""
    for bag, (streams, _) in sample_results.items():
        duration = 920.0 if bag == 'paper_double' else 300.0
        assert len(streams) == int(duration / 0.5) + 1 and streams.unmatched == 0
        [(first, stop)] = turns(streams, P)
        start = streams.elapsed[first - 1]
        want = 540.0 if bag == 'paper_double' else 40.0
        assert want <= start <= want + 2.0
        assert streams.elapsed[stop - 1] - start == pytest.approx(18.0)     # 180 deg at 10 deg/s
        assert streams.truth_heading is not None and streams.live_heading is not None
    truth = np.degrees(sample_results['heading250_two_position'][0].truth_heading)
    assert abs(truth.mean() - 250.0) < 0.05


@pytest.mark.parametrize('bag', list(STORED))
def test_offline_equals_the_live_alignment_node(sample_results, bag):
    """The node's method run offline over the bag gives what the node published live,
    sample by sample.

    The heading topics are latched with depth 1, so a reader may miss an estimate that
    the next one replaced before it was delivered (at 50x the recorder missed the first).
    """
    streams, results = sample_results[bag]
    method = 'double' if bag == 'paper_double' else 'kalman_two_position'
    offline, live = results[method].trace, results[LIVE_LABEL].trace
    has_live = np.isfinite(live.heading[:, 0])
    has_offline = np.isfinite(offline.heading[:, 0])
    assert np.all(has_offline[has_live]) and has_live[-1]
    assert has_live.sum() >= has_offline.sum() - 2
    diff = np.abs(np.angle(np.exp(1j * (offline.heading - live.heading))))[has_live]
    assert diff.max() <= LIVE_TOL_RAD, (
        f'offline differs from the live run by {np.degrees(diff.max()):.2e} deg: have the core '
        'estimators changed since the bags were recorded? (scripts/make_sample_bags.py)')
    assert offline.time_aligned == live.time_aligned


# ---------------------------------------------------------------- replay vs the model loop
def model_streams(duration_s, turn_at_s=None, **physics) -> BagStreams:
    """BagStreams straight from the model (turned at ``turn_at_s``), truth included."""
    model = PlatformModel(PlatformParams(**physics))
    rows = []
    for k in range(int(round(duration_s / model.h)) + 1):
        s = model.sample()
        rows.append(s)
        if turn_at_s is not None and abs(s.t - turn_at_s) < 1e-9:
            model.command_index()
        model.step()
    return BagStreams(
        path=Path('model'), topics={}, stamp_ns=np.array([round(s.t * 1e9) for s in rows]),
        tilt=np.array([s.tilt[0] for s in rows]), velocity=np.array([s.velocity[0] for s in rows]),
        gimbal_angle=np.array([s.gimbal_angle[0] for s in rows]),
        gimbal_rate=np.array([s.gimbal_rate[0] for s in rows]),
        truth_heading=np.array([s.vehicle_heading[0] for s in rows]),
        truth_drift=np.array([s.drift[0] for s in rows]))


def test_run_over_samples_is_the_model_loop():
    """Samples of a model turned when the two-position filter asks (40 s) give the same
    Trace through run_over_samples as run_alignment gives over the model."""
    streams = model_streams(150.0, turn_at_s=P.index_time_s)
    replayed = run_over_samples(make_estimator(P, 1, 'kalman_two_position'), streams)
    direct, _ = run_alignment(PlatformModel(PlatformParams()), make_estimator(P, 1, 'kalman_two_position'),
                              150.0)
    np.testing.assert_allclose(replayed.t, direct.t)
    for field in ('heading', 'sigma', 'error', 'drift', 'drift_sigma'):
        np.testing.assert_allclose(getattr(replayed, field), getattr(direct, field), rtol=0,
                                   atol=1e-12, err_msg=field)
    assert replayed.time_aligned == pytest.approx(direct.time_aligned)    # stamps in whole ns
    assert replayed.extra['time_index_wanted'] == P.index_time_s


def test_schedules_follow_the_recorded_turn():
    """A turn at 100 s, a bag of 400 s: double ends position 1 at the turn and position 2
    with the bag; the one-position methods stop at the turn; the two-position filter runs
    as live.  Without a turn double has no estimate."""
    streams = model_streams(400.0, turn_at_s=100.0)
    double = bag_schedule(P, 'double', streams)
    assert double.params.position1_time_s == 100.0
    assert double.params.position2_time_s == pytest.approx(400.0 - 118.5)
    assert 'position 1 ends at the turn at 100.0 s' in double.note
    trace = run_over_samples(make_estimator(double.params, 1, 'double'), streams)
    assert np.isfinite(trace.heading[-1, 0]) and np.isnan(trace.heading[-2, 0])   # solved at the end
    for method in ('single', 'kalman'):
        s = bag_schedule(P, method, streams)
        assert s.samples == 201 and 'fed up to the turn at 100.0 s' in s.note
    assert bag_schedule(P, 'kalman_two_position', streams).params == P
    still = model_streams(60.0)
    assert bag_schedule(P, 'double', still).problem == 'no turn in the bag'
    assert 'no turn' in bag_schedule(P, 'kalman_two_position', still).note


# ---------------------------------------------------------------- the command line
def test_command_line_prints_the_table_and_writes_csv_and_plots(tmp_path, capsys):
    out = tmp_path / 'out'
    assert analyze.main([str(BAGS / 'paper_two_position'), '--csv', '--out', str(out),
                         '--progress']) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    row = next(line for line in lines if line.startswith('kalman_two_position '))
    error = STORED['paper_two_position']['kalman_two_position'][0]
    assert row.split()[1:4] == [f'{30.0 + error:.3f}', '30.000', f'{error:+.3f}']
    assert any(line.startswith('truth (bag mean)') for line in lines)
    assert 'double: position 1 ends at the turn at 41.0 s' in captured.out
    assert captured.err.count('analyze: reading') == 10 and 'Traceback' not in captured.err
    series = np.genfromtxt(out / 'kalman_two_position.csv', delimiter=',', names=True, dtype=None,
                           encoding=None)
    assert len(series) == 601 and series['error_deg'][-1] == pytest.approx(error, abs=1e-6)
    inputs = np.genfromtxt(out / 'inputs.csv', delimiter=',', names=True)
    assert len(inputs) == 601 and inputs['truth_heading_deg'][0] == pytest.approx(30.0)
    summary = (out / 'summary.csv').read_text().splitlines()
    assert summary[0].startswith('method,time_s,heading_deg') and len(summary) == 1 + 5
    for png in ('heading_error.png', 'platform.png', 'drift.png'):
        data = (out / png).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20_000, png


def test_analysis_of_the_15_min_bag_runs_every_method():
    """Reading the paper_double bag and running all four methods gives each a final
    estimate (how long it takes is bench/bench_all.py's business, not a test's)."""
    streams = read_streams(BAGS / 'paper_double')
    results = run_methods(streams, P, METHODS)
    assert {r.label for r in results} >= {'double', 'kalman_consistent', 'kalman_two_position', 'single'}
    assert all(math.isfinite(r.final()['heading_deg']) for r in results)


# ---------------------------------------------------------------- bags written here
def stamp(t_s):
    ns = round(t_s * 1e9)
    return STORE.types['builtin_interfaces/msg/Time'](sec=ns // 10**9, nanosec=ns % 10**9)


def header(t_s, frame='platform'):
    return STORE.types['std_msgs/msg/Header'](stamp=stamp(t_s), frame_id=frame)


def vector3(t_s, x, y, z=0.0):
    v = STORE.types['geometry_msgs/msg/Vector3'](x=float(x), y=float(y), z=float(z))
    return STORE.types['geometry_msgs/msg/Vector3Stamped'](header=header(t_s), vector=v)


def joint(t_s, angle, rate):
    return STORE.types['sensor_msgs/msg/JointState'](
        header=header(t_s), name=['azimuth'], position=np.array([angle]), velocity=np.array([rate]),
        effort=np.array([], dtype=float))


def imu(t_s, heading):
    Imu = STORE.types['sensor_msgs/msg/Imu']
    x, y, z, w = heading_to_quaternion(heading)
    q = STORE.types['geometry_msgs/msg/Quaternion'](x=x, y=y, z=z, w=w)
    v = STORE.types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0)
    cov = np.zeros(9)
    return Imu(header=header(t_s, 'base_link'), orientation=q, orientation_covariance=cov,
               angular_velocity=v, angular_velocity_covariance=cov, linear_acceleration=v,
               linear_acceleration_covariance=cov)


def write_bag(path, streams: BagStreams, namespaces=('',), truth=True, tilt_type=None):
    """The model's samples as a bag, under each namespace (``''``: none)."""
    kinds = {'platform/tilt': tilt_type or 'geometry_msgs/msg/Vector3Stamped',
             'platform/integrator_velocity': 'geometry_msgs/msg/Vector3Stamped',
             'platform/gimbal': 'sensor_msgs/msg/JointState'}
    if truth:
        kinds['sim/truth/heading'] = 'sensor_msgs/msg/Imu'
    with BagWriter(path) as writer:
        for ns in namespaces:
            for topic, msgtype in kinds.items():
                writer.add_topic(f'{ns}/{topic}', msgtype)
        for i, t in enumerate(streams.t):
            msgs = {'platform/tilt': vector3(t, *streams.tilt[i]),
                    'platform/integrator_velocity': vector3(t, *streams.velocity[i]),
                    'platform/gimbal': joint(t, streams.gimbal_angle[i], streams.gimbal_rate[i]),
                    'sim/truth/heading': imu(t, streams.truth_heading[i])}
            if tilt_type:
                msgs['platform/tilt'] = imu(t, 0.0)
            for ns in namespaces:
                for topic, msgtype in kinds.items():            # bag time: in recording order
                    writer.write(f'{ns}/{topic}', 10**9 + i * 10**6,
                                 STORE.serialize_cdr(msgs[topic], msgtype))


@pytest.fixture(scope='module')
def short_streams():
    return model_streams(20.0)


def test_topics_match_by_suffix_in_any_namespace(tmp_path, short_streams):
    write_bag(tmp_path / 'ns', short_streams, namespaces=('/robot1',))
    streams = read_streams(tmp_path / 'ns')
    assert streams.topics['tilt'] == '/robot1/platform/tilt' and len(streams) == 41
    np.testing.assert_array_equal(streams.velocity, short_streams.velocity)
    np.testing.assert_array_equal(streams.gimbal_rate, short_streams.gimbal_rate)
    np.testing.assert_allclose(streams.truth_heading, short_streams.truth_heading, atol=1e-12)
    assert streams.live_heading is None and streams.truth_drift is None
    write_bag(tmp_path / 'two', short_streams, namespaces=('/a', '/b'))
    with pytest.raises(BagError, match="several topics end in 'platform/tilt'.*--namespace"):
        read_streams(tmp_path / 'two')
    assert read_streams(tmp_path / 'two', namespace='b').topics['gimbal'] == '/b/platform/gimbal'


def test_only_the_first_run_of_a_restarted_recording_is_read(tmp_path, short_streams):
    """A sim/reset mid-recording: the stamps start again at 0; the rest is left out."""
    twice = BagStreams(**{f.name: np.concatenate([getattr(short_streams, f.name)] * 2)
                          if isinstance(getattr(short_streams, f.name), np.ndarray)
                          else getattr(short_streams, f.name)
                          for f in dataclasses.fields(BagStreams)})
    write_bag(tmp_path / 'bag', twice)
    streams = read_streams(tmp_path / 'bag')
    assert len(streams) == len(short_streams) and streams.ignored == 4 * len(short_streams)
    np.testing.assert_array_equal(streams.stamp_ns, short_streams.stamp_ns)


def test_a_bag_without_truth_has_no_error_column(tmp_path, short_streams, capsys):
    write_bag(tmp_path / 'bag', short_streams, truth=False)
    assert analyze.main([str(tmp_path / 'bag'), '--method', 'kalman_two_position',
                         '--no-plots']) == 0
    out = capsys.readouterr().out
    assert 'truth: none in the bag' in out
    row = next(line for line in out.splitlines() if line.startswith('kalman_two_position'))
    assert row.split()[2:4] == ['-', '-']           # truth and error


# ---------------------------------------------------------------- bad input
def mcap_of(bag: Path) -> Path:
    [f] = bag.glob('*.mcap')
    return f


def copy_bag(tmp_path, name='bag') -> Path:
    dst = tmp_path / name
    dst.mkdir()
    src = BAGS / 'paper_two_position'
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def largest_chunk(data: bytes) -> tuple[int, int]:
    """Offset and length of the body of the largest MCAP chunk record (it holds sensor
    data: a reader skips chunks without the topics it reads)."""
    chunks, pos = [], 8                         # after the magic
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, pos)
        if opcode == 0x06:
            chunks.append((length, pos + 9))
        pos += 9 + length
    length, offset = max(chunks)
    return offset, length


def damage(kind: str, tmp_path: Path) -> Path:
    """A bag (or path) damaged in the way ``kind`` says."""
    if kind == 'missing path':
        return tmp_path / 'nothing'
    if kind == 'directory without a bag':
        (tmp_path / 'empty').mkdir()
        return tmp_path / 'empty'
    if kind == 'not a bag file':
        (tmp_path / 'notes.txt').write_text('hello')
        return tmp_path / 'notes.txt'
    if kind == 'bag without the sensor topics':
        with BagWriter(tmp_path / 'clock_only') as writer:
            writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        return tmp_path / 'clock_only'
    if kind == 'tilt of the wrong type':
        write_bag(tmp_path / 'wrong', model_streams(2.0), tilt_type='sensor_msgs/msg/Imu')
        return tmp_path / 'wrong'
    bag = copy_bag(tmp_path)
    f = mcap_of(bag)
    data = bytearray(f.read_bytes())
    if kind == 'truncated mcap':
        f.write_bytes(data[:len(data) // 2])
    elif kind == 'empty mcap':
        f.write_bytes(b'')
    elif kind == 'corrupt chunk':
        offset, length = largest_chunk(data)
        middle = offset + length // 2
        data[middle:middle + 64] = bytes(b ^ 0x5A for b in data[middle:middle + 64])
        f.write_bytes(data)
    elif kind == 'corrupt summary':
        summary_start = struct.unpack_from('<Q', data, len(data) - 8 - 29 + 9)[0]
        data[summary_start + 1:summary_start + 9] = b'\xff' * 8     # first record's length
        f.write_bytes(data)
    elif kind == 'garbage mcap':
        f.write_bytes(np.random.default_rng(0).bytes(len(data)))
    elif kind == 'unfinished bag':
        (bag / 'metadata.yaml').unlink()
    return bag


BAD = ('missing path', 'directory without a bag', 'not a bag file', 'bag without the sensor topics',
       'tilt of the wrong type', 'truncated mcap', 'empty mcap', 'corrupt chunk', 'corrupt summary',
       'garbage mcap', 'unfinished bag')


@pytest.mark.parametrize('kind', BAD)
def test_bad_input_is_one_line_and_exit_status_1(tmp_path, kind):
    path = damage(kind, tmp_path)
    done = subprocess.run([sys.executable, '-m', 'gyrocompass_ros.analysis.cli.analyze', str(path),
                           '--no-plots'], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, (kind, done.stdout, done.stderr)
    assert 'Traceback' not in done.stderr
    [line] = done.stderr.strip().splitlines()
    assert line.startswith(f'analyze: {path}'), line


def test_a_refused_params_file_is_one_line(tmp_path, capsys):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    latitude_deg: 95.0\n')
    assert analyze.main([str(BAGS / 'paper_two_position'), '--params-file', str(params)]) == 1
    [line] = capsys.readouterr().err.strip().splitlines()
    assert 'latitude_deg' in line and line.startswith('analyze: ')


def test_a_params_file_that_is_a_fifo_is_one_line(tmp_path, capsys):
    params = tmp_path / 'p.yaml'
    os.mkfifo(params)
    assert analyze.main([str(BAGS / 'paper_two_position'), '--params-file', str(params)]) == 1
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line == f'analyze: {params}: not a regular file (FIFO, socket or device?); ' \
        'a params file must be a regular file'


def test_metadata_claims_are_warnings_and_the_data_is_analysed(tmp_path, capsys):
    """A metadata.yaml claiming 99,999 messages per topic: the same table, and warnings."""
    bag = tmp_path / 'bag'
    shutil.copytree(BAGS / 'paper_two_position', bag)
    text = (bag / 'metadata.yaml').read_text()
    (bag / 'metadata.yaml').write_text(re.sub(r'message_count: \d+', 'message_count: 99999', text))
    assert analyze.main([str(BAGS / 'paper_two_position'), '--no-plots', '--method', 'double']) == 0
    honest = capsys.readouterr()
    assert analyze.main([str(bag), '--no-plots', '--method', 'double']) == 0
    lied = capsys.readouterr()
    table = [line for line in lied.out.splitlines() if line.startswith('double')]
    assert table and table == [line for line in honest.out.splitlines() if line.startswith('double')]
    assert honest.err == ''
    warnings = lied.err.strip().splitlines()
    held = int(re.search(r'^  message_count: (\d+)', text, re.M).group(1))     # the bag's own total
    assert warnings[0] == f'analyze: warning: {bag / "metadata.yaml"}: claims 99999 messages; ' \
        f'the data files hold {held}'
    assert len(warnings) == 1 + 10          # the total, and each of the ten topics


def test_a_step_other_than_the_bag_s_is_refused(tmp_path, capsys):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    step_s: 1.0\n')
    assert analyze.main([str(BAGS / 'paper_two_position'), '--params-file', str(params)]) == 1
    [line] = capsys.readouterr().err.strip().splitlines()
    assert 'the samples are 0.5 s apart but step_s = 1 s' in line


def test_live_trace_reads_the_node_s_published_sigma(sample_results):
    streams, _ = sample_results['paper_two_position']
    live = live_trace(streams, P)
    sigma = live.sigma[np.isfinite(live.sigma[:, 0]), 0]
    assert sigma[0] == pytest.approx(np.pi)           # unaligned: the node reports 180 deg
    assert sigma[-1] < 0.1 * DEG
    assert live.time_aligned == pytest.approx(60.5)
