"""The strapdown pipeline over real DDS: ``imu_simulator`` + ``alignment`` (``input:=imu``) +
``recorder`` (issue 23), each test on a private domain and namespace.

- the simulator and the alignment node, the recorder running: every IMU message taken by both,
  the rotation commanded through ``turntable/rotate``, every published heading within 4 of its
  sigmas of the truth, roll and pitch estimated;
- the bag round trip: the recorded bag replayed offline through the same session gives every
  live heading to the bit, and ``analyze``'s strapdown filter the live heading;
- no turntable: the node says in the log and in ``/diagnostics`` that the vehicle should be
  turned, and finds the turn (the simulator's schedule) from the gyros;
- a frame that does not match: an error status, no heading;
- clean shutdown of the new node (and of the alignment node on its IMU input) at random moments.
"""
import dataclasses
import math
import time
import uuid

import numpy as np
import pytest

from conftest import next_domain_id

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from gyrocompass_ros.contract import STRAPDOWN_TOPICS  # noqa: E402
from gyrocompass_ros.core.rep103 import quaternion_to_heading  # noqa: E402
from gyrocompass_ros.nodes.imu_simulator import ImuSimulator  # noqa: E402
from gyrocompass_ros.nodes.recorder import Recorder  # noqa: E402
from gyrocompass_ros.nodes.strapdown_alignment import StrapdownAlignmentNode  # noqa: E402

pytestmark = pytest.mark.ros
RATE = 200.0
RTF = 25.0


class Rig:
    """A context, an executor and a namespace of the test's own; the nodes it makes spin together."""

    def __init__(self):
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=next_domain_id())
        self.ns = f'/sd_{uuid.uuid4().hex[:10]}'
        self.where = dict(namespace=self.ns, cli_args=['--ros-args', '-r', f'/clock:={self.ns}/clock',
                                                       '-r', f'/diagnostics:={self.ns}/diagnostics'])
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.nodes = []

    def add(self, cls, **params):
        node = cls(context=self.ctx, **self.where,
                   parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def spin_until(self, predicate, timeout_s):
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def close(self):
        for node in reversed(self.nodes):
            if hasattr(node, 'close'):
                node.close()
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        rclpy.shutdown(context=self.ctx)


def alignment(rig, **params):
    return rig.add(StrapdownAlignmentNode, use_sim_time=True, input='imu', sample_rate_hz=RATE, **params)


def simulator(rig, duration_s, subscribers, **params):
    return rig.add(ImuSimulator, sample_rate_hz=RATE, real_time_factor=RTF, duration_s=duration_s,
                   wait_for_subscribers=subscribers, wait_settle_s=0.2, seed=7, **params)


def diagnostics_log(rig):
    seen = []
    listener = rig.add(_Listener)
    listener.create_subscription(DiagnosticArray, '/diagnostics', seen.append, 100)
    return seen


class _Listener(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__('listener', **kwargs)


def statuses(seen):
    out = []
    for msg in seen:
        for s in msg.status:
            if s.name == 'alignment':
                out.append((s.level[0], s.message, {kv.key: kv.value for kv in s.values}))
    return out


# ------------------------------------------------------------------ the live run, recorded
@pytest.fixture(scope='module')
def live(tmp_path_factory):
    """150 s at 25x: the simulator waits for the alignment and the recorder; the alignment commands
    one rotation at 60 s.  Returns what the test needs after the nodes are gone."""
    out = tmp_path_factory.mktemp('strapdown') / 'bag'
    rig = Rig()
    try:
        node = alignment(rig)
        recorder = rig.add(Recorder, use_sim_time=True, output_dir=str(out), topics=list(STRAPDOWN_TOPICS),
                           queue_depth=20000, take_batch=2000)
        sim = simulator(rig, 150.0, 2)
        imu = f'{rig.ns}/imu/data_raw'
        assert rig.spin_until(lambda: sim.finished, 60.0), 'the simulator did not finish'
        sent = sim.published['imu/data_raw']
        truth = f'{rig.ns}/sim/truth/heading'
        headings = f'{rig.ns}/alignment/heading'
        assert rig.spin_until(lambda: node.received['imu/data_raw'] == sent
                              and recorder.topic_counts.get(imu, 0) == sent
                              and recorder.topic_counts.get(truth, 0) == sim.published['sim/truth/heading']
                              and recorder.topic_counts.get(headings, 0)
                              == node.published['alignment/heading'],
                              20.0), (sent, node.received, recorder.topic_counts)
        recorder.close()
        result = dict(bag=out, ns=rig.ns, sent=sent, node_received=node.received['imu/data_raw'],
                      recorded=recorder.topic_counts.get(imu, 0), batches=node.batches,
                      recorded_headings=recorder.topic_counts.get(headings, 0),
                      commanded=getattr(sim.model, '_commanded', 0), plan=list(node.session.plan.state),
                      status=node.session.status(), estimate=node.session.estimate,
                      params=node.params, input=node.input, rtf=sim.achieved_real_time_factor())
    finally:
        rig.close()
    return result


def truth_and_headings(bag, ns):
    from gyrocompass_ros.bag import BagReader

    truth_t, truth, out = [], [], []
    with BagReader(bag) as reader:
        topics = [f'{ns}/sim/truth/heading', f'{ns}/alignment/heading']
        for topic, _, _, msg in reader.decoded_messages(topics):
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            q = msg.orientation
            h = float(quaternion_to_heading((q.x, q.y, q.z, q.w)))
            if topic.endswith('truth/heading'):
                truth_t.append(t)
                truth.append(h)
            else:
                out.append((t, h, math.sqrt(msg.orientation_covariance[8]), msg))
    truth_t, truth = np.array(truth_t), np.unwrap(np.array(truth))
    return truth_t, truth, out


def test_simulator_alignment_and_recorder_align_within_4_sigma(live):
    assert live['node_received'] == live['sent'] == live['recorded']          # 0 lost
    assert live['batches'] < live['sent'] / 5                                 # taken in batches
    assert live['commanded'] == 1 and live['plan'] == ['seen']                # through turntable/rotate
    level, message, values = live['status']
    assert level == 0 and message.startswith('aligned'), message
    truth_t, truth, headings = truth_and_headings(live['bag'], live['ns'])
    assert len(headings) >= 140 and live['recorded_headings'] == len(headings)
    ratios = []
    for t, h, sigma, msg in headings:
        k = int(np.searchsorted(truth_t, t))
        if 0 < k < truth_t.size:
            true = np.interp(t, truth_t, truth)
            ratios.append(abs(math.remainder(h - true, 2 * math.pi)) / sigma)
            assert msg.header.frame_id == 'base_link' and msg.angular_velocity_covariance[0] == -1.0
    assert len(ratios) >= len(headings) - 2 and max(ratios) < 4.0    # all but the ends of the truth
    t, h, sigma, msg = headings[-1]
    assert math.degrees(sigma) < 0.1
    # roll and pitch estimated: the vehicle's mean 0.5 deg and -1 deg (FLU: pitch +1 deg), with sigmas
    q = msg.orientation
    roll = math.atan2(2 * (q.w * q.x + q.y * q.z), 1 - 2 * (q.x ** 2 + q.y ** 2))
    pitch = math.asin(2 * (q.w * q.y - q.z * q.x))
    assert abs(math.degrees(roll) - 0.5) < 0.15 and abs(math.degrees(pitch) - 1.0) < 0.15
    assert 0 < msg.orientation_covariance[0] < math.radians(0.01) ** 2
    assert values['input'] == 'imu' and values['gyro_covariance'] == 'given'


def test_the_recorded_bag_gives_the_live_headings_offline(live):
    from gyrocompass_ros.analysis.replay.strapdown_analyze import read_imu, run_methods
    from gyrocompass_ros.bag import BagReader
    from gyrocompass_ros.core.strapdown.session import StrapdownSession
    from gyrocompass_ros.core.strapdown.wire import decode_imu

    _, _, headings = truth_and_headings(live['bag'], live['ns'])
    session = StrapdownSession(live['params'], live['input'])
    replayed = []
    with BagReader(live['bag']) as reader:
        raw = [m.rawdata for m in reader.messages([f"{live['ns']}/imu/data_raw"])]
    for a in range(0, len(raw), 777):                    # any batching gives the same blocks
        replayed += session.offer(decode_imu(raw[a:a + 777]))
    live_by_stamp = {round(t * 1e9): (h, s) for t, h, s, _ in headings}
    # the first heading message is latched over (depth 1), the rest are in the bag
    matched = [(e, live_by_stamp[e.stamp_ns]) for e in replayed if e.stamp_ns in live_by_stamp]
    assert len(matched) >= len(headings) - 1
    for e, (h, s) in matched:
        assert abs(math.remainder(e.heading - h, 2 * math.pi)) < 1e-9 and abs(e.sigma - s) < 1e-9
    # analyze, fed by its own reader and its own blocks up to the live run's last heading, ends there
    e = live['estimate']
    rec = read_imu(live['bag'], f"{live['ns']}/imu/data_raw")
    n = int(np.searchsorted(rec.t, e.stamp_ns * 1e-9, side='right'))
    rec = dataclasses.replace(rec, t=rec.t[:n], gyro=rec.gyro[:n], accel=rec.accel[:n])
    res = run_methods(rec, live['params'], methods=('strapdown_kalman',))['strapdown_kalman']
    assert res['aligned']
    assert abs(math.remainder(math.radians(res['heading_deg']) - e.heading, 2 * math.pi)) < 1e-9
    assert abs(math.radians(res['sigma_deg']) - e.sigma) < 1e-9


def test_without_a_turntable_it_asks_for_the_turn_and_sees_it_from_the_gyros():
    rig = Rig()
    try:
        seen = diagnostics_log(rig)
        node = alignment(rig, rotation_time_s=30.0, coarse_time_s=30.0)
        sim = simulator(rig, 75.0, 1, turntable=False, rotation_count=1, rotation_time_s=32.0)
        assert rig.spin_until(lambda: sim.finished and node.received['imu/data_raw']
                              == sim.published['imu/data_raw'], 60.0)
        rig.spin_until(lambda: False, 0.3)
        msgs = [m for _, m, _ in statuses(seen)]
        assert any('turn the vehicle 180 deg about the vertical now' in m for m in msgs), msgs[-5:]
        assert node.session.plan.state == ['seen'] and node.session.estimator.rotations == 1
        assert 'seen' in statuses(seen)[-1][2]['rotation']
    finally:
        rig.close()


def test_a_frame_that_does_not_match_is_an_error_and_no_heading():
    rig = Rig()
    try:
        seen = diagnostics_log(rig)
        node = alignment(rig)
        sim = simulator(rig, 15.0, 1, imu_frame_id='imu')
        assert rig.spin_until(lambda: sim.finished and node.received['imu/data_raw']
                              == sim.published['imu/data_raw'], 60.0)
        rig.spin_until(lambda: len(seen) and statuses(seen)[-1][0] == 2, 5.0)
        level, message, values = statuses(seen)[-1]
        assert level == 2 and "frame 'imu' does not match imu_frame_id 'imu_link'" in message
        assert values['wrong_frame'] == 'imu' and int(values['rejected_frame']) > 0
        assert node.published['alignment/heading'] == 0
        assert node.session.gate.rejected['frame'] == sim.published['imu/data_raw']
    finally:
        rig.close()


# ------------------------------------------------------------------ shutdown
def test_imu_simulator_stops_cleanly(tmp_path):
    from test_shutdown import node, stress
    stress(node('imu_simulator', '-p', 'real_time_factor:=200.0', '-p', 'sample_rate_hz:=200.0'),
           'IMU at latitude', 4, tmp_path)


# ------------------------------------------------------------------ the launch file
def test_strapdown_launch_file_starts_a_consistent_run(monkeypatch, tmp_path):
    """What ``launch/strapdown.launch.py`` relies on, without the launch packages (stand-ins, as
    ``test_launch_file_starts_a_consistent_run``): its arguments, a params file per grade that
    exists, the three nodes with their entry points, the alignment on its IMU input (which its
    ``main()`` sees in the parameters launch_ros writes) on sim time, the recorder's topics, and
    the simulator waiting for one or two subscribers."""
    import importlib.util
    import re
    from pathlib import Path

    import yaml
    from test_ros_edges import _evaluate, _Recorded, _stub_launch

    from gyrocompass_ros.core.strapdown.params import STRAPDOWN_METHODS
    from gyrocompass_ros.nodes.strapdown_alignment import is_imu_input

    repo = Path(__file__).resolve().parents[2]
    _stub_launch(monkeypatch)
    spec = importlib.util.spec_from_file_location('sd_launch', repo / 'launch' / 'strapdown.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    (entities,) = module.generate_launch_description().args
    arguments = {e.args[0]: e.kwargs for e in entities if type(e).__name__ == 'DeclareLaunchArgument'}
    nodes = {e.kwargs['executable']: e.kwargs for e in entities if type(e).__name__ == 'Node'}
    assert set(arguments) >= {'grade', 'params_file', 'method', 'namespace', 'real_time_factor', 'duration_s',
                              'turntable', 'record'}
    assert sorted(arguments['method']['choices']) == sorted(STRAPDOWN_METHODS)
    for grade in arguments['grade']['choices']:
        # the default params file: share/<pkg>/config/strapdown_<grade>.yaml, a file of config/
        path = arguments['params_file']['default_value'].args[0]
        assert isinstance(path[-1], _Recorded)
        assert (repo / 'config' / _evaluate(path[-1], {'grade': grade})).is_file()
    assert set(nodes) == {'imu_simulator', 'alignment', 'recorder'}
    scripts = (repo / 'setup.py').read_text()
    for exe in nodes:
        assert re.search(rf"'{exe} = gyrocompass_ros\.", scripts), exe

    def overrides(exe):
        merged = {}
        for p in nodes[exe]['parameters']:
            if isinstance(p, dict):
                merged.update(p)
        return merged
    align = overrides('alignment')
    assert align['use_sim_time'] is True and align['input'] == 'imu'
    assert align['method'].args == ('method',)
    # launch_ros hands dict parameters over in a params file under /**: main() reads the input there
    written = tmp_path / 'launch_params.yaml'
    written.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'input': 'imu'}}}))
    assert is_imu_input(['alignment', '--ros-args', '--params-file', str(written)])
    assert not is_imu_input(['alignment', '--ros-args', '-p', 'method:=double'])
    assert overrides('recorder')['use_sim_time'] is True
    assert tuple(overrides('recorder')['topics']) == STRAPDOWN_TOPICS
    assert overrides('recorder')['take_batch'] > 1
    depth = overrides('imu_simulator')['qos_depth']
    assert overrides('recorder')['queue_depth'] == depth == align['qos_depth']
    wait = overrides('imu_simulator')['wait_for_subscribers']
    for record, expected in (('true', 2), ('false', 1)):
        assert _evaluate(wait.args[0], {'record': record}) == expected
    assert nodes['recorder']['condition'].args[0].args == ('record',)


def test_alignment_on_its_imu_input_stops_cleanly(tmp_path):
    """``alignment`` with ``input:=imu`` runs the strapdown node (its main() hands over), busy
    with diagnostics every 10 ms, and stops at SIGINT/SIGTERM at random moments."""
    from test_shutdown import node, stress
    stress(node('alignment', '-p', 'input:=imu', '-p', 'diagnostics_period_s:=0.01'),
           'strapdown alignment by', 2, tmp_path)


def test_alignment_help_names_both_inputs_and_the_grade_files_are_known_parameters():
    import subprocess
    import sys
    from pathlib import Path

    from gyrocompass_ros.core.schema import load_yaml
    from gyrocompass_ros.nodes.ros_params import known_parameters

    out = subprocess.run([sys.executable, '-m', 'gyrocompass_ros.nodes.alignment', '--help'],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for name in ('input (string', 'imu_frame_id', 'not_parked_force_m_s2', 'coarse_time_s', 'method',
                 'kalman_variant'):
        assert name in out.stdout, name
    # a grade file under /** configures every node: nobody warns of its names
    known = known_parameters()
    repo = Path(__file__).resolve().parents[2]
    for grade in ('navigation', 'tactical', 'mems'):
        assert set(load_yaml(repo / 'config' / f'strapdown_{grade}.yaml')) <= known
    assert {'turntable', 'imu_frame_id', 'covariance', 'not_parked_velocity_m_s',
            'rotation_attempts'} <= known


def test_simulator_period_starts_are_the_per_sample_rule():
    """The samples a /clock or truth message goes with, found a block at a time, are the ones the
    per-sample rule picks (a message at the first stamp at or after the next period's start) across
    blocks of any size, periods and steps that do not divide each other included."""
    import numpy as np

    from gyrocompass_ros.nodes.imu_simulator import _period_starts

    rng = np.random.default_rng(3)
    for _ in range(200):
        period, h = int(rng.integers(1, 50)) * 1_000_000, int(rng.integers(1, 20)) * 1_000_000
        t = want_next = got_next = 0
        for _ in range(6):
            n = int(rng.integers(0, 40))
            stamps = t + h * np.arange(n, dtype=np.int64)
            t += h * n
            want = []
            for k, s in enumerate(stamps.tolist()):
                if s >= want_next:
                    want.append(k)
                    want_next = (s // period + 1) * period
            got = _period_starts(stamps, got_next, period)
            if got.size:
                got_next = (int(stamps[got[-1]]) // period + 1) * period
            assert got.tolist() == want
            assert got_next == want_next
