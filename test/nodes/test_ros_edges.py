"""The edges a robot stack meets (issue 10): --help, ranges, bad arguments, non-regular
files, a full disk, unknown parameters, the launch file, the index call under loss."""
import dataclasses
import errno
import importlib.util
import os
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import pytest

from gyrocompass_ros.bag import BagError, BagReader, BagWriter, recover_bag
from gyrocompass_ros.core.params import METHODS, AlignmentParams, PlatformParams
from gyrocompass_ros.core.schema import ParameterError

REPO = Path(__file__).resolve().parents[2]
NODES = ('platform_simulator', 'alignment', 'recorder', 'player')
QUICK_S = 30          # a refusal is immediate; this only bounds a hang


def run_module(module, *args, timeout=QUICK_S, env=None):
    return subprocess.run([sys.executable, '-m', module, *args], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO, env=env)


def one_line_error(proc, *words):
    """Exit status 1, one non-empty stderr line containing ``words``, no traceback."""
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert 'Traceback' not in proc.stderr and len(lines) == 1, proc.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


# ---------------------------------------------------------------------------------- --help
def node_schemas():
    pytest.importorskip('rclpy')
    from gyrocompass_ros.nodes.alignment import AlignmentNode
    from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator
    from gyrocompass_ros.nodes.player import Player
    from gyrocompass_ros.nodes.recorder import Recorder
    return {'platform_simulator': PlatformSimulator.SCHEMAS, 'alignment': AlignmentNode.SCHEMAS,
            'recorder': Recorder.SCHEMAS, 'player': Player.SCHEMAS}


@pytest.mark.parametrize('flag', ['--help', '-h'])
@pytest.mark.parametrize('node', NODES)
def test_every_node_prints_its_usage_and_exits_0(node, flag, tmp_path):
    """--help lists every parameter with its type, default and unit, and starts nothing
    (the recorder creates no bag)."""
    schemas = node_schemas()[node]
    proc = subprocess.run([sys.executable, '-m', f'gyrocompass_ros.nodes.{node}', flag],
                          capture_output=True, text=True, timeout=QUICK_S, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f'usage: ros2 run gyrocompass_ros {node}')
    for schema in schemas:
        for f in dataclasses.fields(schema):
            [line] = [x for x in proc.stdout.splitlines() if x.startswith(f'  {f.name} (')]
            assert 'default' in line
            unit = f.metadata.get('unit')
            if unit and unit != '1':
                assert f'unit {unit}' in line, line
    assert not (tmp_path / 'bags').exists()      # the recorder did not start


def test_offline_tools_print_usage():
    for module in ('gyrocompass_ros.bag.recover_cli', 'gyrocompass_ros.analysis.cli.analyze'):
        proc = run_module(module, '--help')
        assert proc.returncode == 0 and proc.stdout.startswith('usage:'), proc.stderr


def test_recover_is_a_console_script():
    text = (REPO / 'setup.py').read_text()
    assert "'recover = gyrocompass_ros.bag.recover_cli:main'" in text


# ---------------------------------------------------------------------------------- ranges
# Fields deliberately without an upper bound: the azimuth loop's tau (the lead changes
# its meaning), angles bounded by their nature elsewhere.
UNBOUNDED_OK = {'azimuth_stabilisation_tau_s'}


def numeric_fields():
    schemas = {s.__name__: s for v in node_schemas().values() for s in v}
    for schema in schemas.values():
        for f in dataclasses.fields(schema):
            if f.type in ('float', 'int', float, int) and f.metadata.get('choices') is None:
                yield schema, f


def test_every_numeric_parameter_has_both_bounds():
    missing = [f'{s.__name__}.{f.name}' for s, f in numeric_fields()
               if f.name not in UNBOUNDED_OK
               and (f.metadata.get('min') is None or f.metadata.get('max') is None)]
    assert not missing


def test_every_default_is_inside_its_range():
    for schema, f in numeric_fields():
        schema()       # the defaults pass the schema's own check


@pytest.mark.parametrize('schema_name,name,value', [
    ('PlatformParams', 'step_s', 1e-9),               # saturated a core
    ('PlatformParams', 'step_s', 100.0),
    ('PlatformParams', 'random_drift_mu_per_s', 1e-300),
    ('PlatformParams', 'seed', 2**40),
    ('AlignmentNodeParams', 'diagnostics_period_s', 1e-9),
    ('AlignmentNodeParams', 'index_retry_s', 1e-9),
    ('AlignmentNodeParams', 'index_reply_timeout_s', 0.0),
    ('SimulatorNodeParams', 'real_time_factor', 1e-300),   # froze the simulator
    ('SimulatorNodeParams', 'real_time_factor', 1e9),
    ('SimulatorNodeParams', 'duration_s', 1e12),
    ('RecorderParams', 'flush_period_s', 1e-9),
    ('RecorderParams', 'discovery_period_s', 1e-9),
    ('RecorderParams', 'queue_depth', 0),
    ('PlayerParams', 'rate', 1e-300),
    ('PlayerParams', 'clock_rate_hz', 1e9),
    ('AlignmentParams', 'duration_s', 1e12),
])
def test_senseless_values_are_refused(schema_name, name, value):
    schema = {s.__name__: s for v in node_schemas().values() for s in v}[schema_name]
    with pytest.raises(ParameterError, match=f"'{name}'"):
        schema(**{name: value})


def test_tiny_step_refused_by_the_node_in_one_line():
    proc = run_module('gyrocompass_ros.nodes.platform_simulator', '--ros-args',
                      '-p', 'real_time_factor:=1e-300')
    one_line_error(proc, "'real_time_factor'")


def test_core_schemas_bound_what_they_can():
    for schema in (PlatformParams, AlignmentParams):
        schema()
    assert PlatformParams.field_map()['step_s'].metadata['min'] > 0


# ---------------------------------------------------------------------------------- arguments
def test_recorder_with_empty_output_dir_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'gyrocompass_ros.nodes.recorder',
                           '--ros-args', '-p', 'output_dir:='], capture_output=True, text=True,
                          timeout=QUICK_S, cwd=tmp_path)
    one_line_error(proc, 'recorder', 'output_dir')
    assert not (tmp_path / 'bags').exists()


def test_player_with_empty_bag_is_one_line():
    one_line_error(run_module('gyrocompass_ros.nodes.player', '--ros-args', '-p', 'bag:='),
                   'bag')


# ---------------------------------------------------------------------------------- files
@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / 'f.mcap'
    os.mkfifo(path)
    return path


def test_a_fifo_is_not_a_bag(fifo):
    start = time.monotonic()
    with pytest.raises(BagError, match='regular file'):
        BagReader(fifo)
    with pytest.raises(BagError, match='regular file'):
        recover_bag(fifo)
    assert time.monotonic() - start < 5


def test_a_fifo_inside_a_bag_directory_is_refused_or_not_read(tmp_path):
    """A FIFO the metadata does not name is never opened (a warning names it); in a bag
    without metadata (a killed recording, every *.mcap is read) it is refused."""
    bag = tmp_path / 'bag'
    BagWriter(bag).close()
    os.mkfifo(bag / 'bag_1.mcap')
    with BagReader(bag) as reader:
        assert reader.warnings == [f'{bag}: bag_1.mcap not in metadata.yaml: not read']
    (bag / 'metadata.yaml').unlink()
    with pytest.raises(BagError, match='regular file'):
        recover_bag(bag)


@pytest.mark.parametrize('kind', ['fifo', 'directory'])
def test_a_non_regular_file_the_metadata_names_is_refused(tmp_path, kind):
    """metadata.yaml naming data.bin, a FIFO (it hung analyze, and the player past SIGTERM)
    or a directory: one error line from the reader, recover, analyze and the player."""
    bag = tmp_path / 'bag'
    BagWriter(bag).close()
    info = (bag / 'metadata.yaml').read_text().replace('bag_0.mcap', 'data.bin')
    (bag / 'metadata.yaml').write_text(info)
    os.mkfifo(bag / 'data.bin') if kind == 'fifo' else (bag / 'data.bin').mkdir()
    for call in (BagReader, recover_bag):
        with pytest.raises(BagError, match='data.bin: .*must be a regular file'):
            call(bag)
    one_line_error(run_module('gyrocompass_ros.analysis.cli.analyze', str(bag), '--no-plots'),
                   'data.bin', 'regular file')
    pytest.importorskip('rclpy')
    one_line_error(run_module('gyrocompass_ros.nodes.player', '--ros-args', '-p', f'bag:={bag}'),
                   'data.bin', 'regular file')


def test_a_directory_named_mcap_is_a_bag_error(tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'x.mcap').mkdir()
    with pytest.raises(BagError, match='directory'):
        recover_bag(bag)
    with pytest.raises(BagError):
        recover_bag(bag / 'x.mcap')


def test_analyze_and_player_refuse_a_fifo_quickly(fifo):
    one_line_error(run_module('gyrocompass_ros.analysis.cli.analyze', str(fifo)), 'regular file')
    pytest.importorskip('rclpy')
    one_line_error(run_module('gyrocompass_ros.nodes.player', '--ros-args', '-p', f'bag:={fifo}'),
                   'regular file')


def test_recover_command_on_a_killed_bag(tmp_path):
    bag = tmp_path / 'bag'
    writer = BagWriter(bag)
    writer.add_topic('/x', 'std_msgs/msg/Float64')
    for i in range(10):
        writer.write('/x', i, b'\x00\x01\x00\x00' + bytes(8))
    writer.flush()
    writer.abort()                                   # what SIGKILL leaves
    proc = run_module('gyrocompass_ros.bag.recover_cli', str(bag))
    assert proc.returncode == 0, proc.stderr
    assert '10 messages recovered' in proc.stdout and '/x: 10' in proc.stdout
    with BagReader(tmp_path / 'bag_recovered') as reader:
        assert reader.message_count == 10
    one_line_error(run_module('gyrocompass_ros.bag.recover_cli', str(tmp_path / 'none')),
                   'recover:', 'no such')


# ---------------------------------------------------------------------------------- full disk
FULL_DISK = textwrap.dedent('''
    import builtins, errno, sys
    import gyrocompass_ros.bag.writer as w
    LIMIT = int(sys.argv[1])

    class Full:
        """A file on a disk that holds LIMIT bytes: then ENOSPC, as on a full tmpfs."""
        def __init__(self, f):
            self.f, self.n = f, 0
        def write(self, data):
            room = LIMIT - self.n
            if len(data) > room:
                self.f.write(bytes(data)[:max(room, 0)])
                self.n = LIMIT
                raise OSError(errno.ENOSPC, 'No space left on device')
            self.n += len(data)
            return self.f.write(data)
        def __getattr__(self, name):
            return getattr(self.f, name)

    def fake_open(path, mode='r', *a, **k):
        f = builtins.open(path, mode, *a, **k)
        return Full(f) if 'b' in mode else f
    w.open = fake_open
    from gyrocompass_ros.nodes.recorder import main
    sys.exit(main(sys.argv[2:]))
''')


@pytest.mark.ros
def test_recorder_on_a_full_disk_stops_with_one_error_and_exit_1(ros_context, executor,
                                                                 private_ns, tmp_path):
    """ENOSPC while writing: one error line (then what became of the bag), exit 1, and the
    bag is finalised or recoverable -- never a traceback.  The disk holds 200 kB, several
    chunks even when a loaded machine lets the first chunk grow (with 20 kB the first
    chunk alone could overflow it, leaving nothing to recover)."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from conftest import create_matched_publisher, spin_until

    node = Node('tilt_source', context=ros_context, **private_ns)
    executor.add_node(node)
    pub, matched = create_matched_publisher(
        node, Vector3Stamped, 'platform/tilt',
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    bag = tmp_path / 'bag'
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_context.get_domain_id()))
    proc = subprocess.Popen(
        [sys.executable, '-c', FULL_DISK, '200000', '--ros-args',
         '-r', f"__ns:={private_ns['namespace']}", '-p', f'output_dir:={bag}',
         '-p', 'topics:=[platform/tilt]', '-p', 'flush_period_s:=0.1'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert spin_until(executor, lambda: matched.count >= 1, 20), 'recorder never matched'
        msg = Vector3Stamped()
        deadline = time.monotonic() + 20
        i = 0
        while proc.poll() is None and time.monotonic() < deadline:
            msg.header.stamp.sec = i
            pub.publish(msg)
            i += 1
            executor.spin_once(timeout_sec=0.001)
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 1, err
    assert 'Traceback' not in err, err
    errors = [line for line in err.splitlines() if '[ERROR]' in line]
    assert errors and 'No space left on device' in errors[0], err
    assert len(errors) <= 2, err
    if (bag / 'metadata.yaml').exists():
        with BagReader(bag) as reader:
            assert reader.message_count > 0
    else:
        assert 'recover' in errors[-1], err
        assert recover_bag(bag).message_count > 0


def test_writer_close_on_a_full_disk_is_one_bag_error(tmp_path):
    writer = BagWriter(tmp_path / 'bag')
    writer.add_topic('/x', 'std_msgs/msg/Float64')
    writer.write('/x', 1, b'\x00\x01\x00\x00' + bytes(8))
    writer.flush()

    def full(*_):
        raise OSError(errno.ENOSPC, 'No space left on device')
    writer._stream.write = full
    with pytest.raises(BagError, match='recover'):
        writer.close()
    assert writer.closed
    assert recover_bag(tmp_path / 'bag').message_count == 1


# ---------------------------------------------------------------------------------- unknown keys
@pytest.mark.ros
def test_unknown_parameters_warn_once_each(ros_context, tmp_path):
    """A misspelt key in a /** or node section, or a -p, is named; keys of our other
    nodes under /** are not (one file configures every node)."""
    from gyrocompass_ros.nodes.alignment import AlignmentNode
    from gyrocompass_ros.nodes.ros_params import warn_unknown_parameters

    params = tmp_path / 'p.yaml'
    params.write_text(textwrap.dedent("""
        /**:
          ros__parameters:
            lattitude_deg: 60.0
            real_time_factor: 20.0
            drift_x_deg_h: 3.0
            output_dir: /tmp/x
        alignment:
          ros__parameters:
            methd: double
            use_sim_time: true
        platform_simulator:
          ros__parameters:
            not_for_alignment: 1.0
    """))
    node = AlignmentNode(context=ros_context, cli_args=[
        '--ros-args', '--params-file', str(params), '-p', 'k_nn_m_s:=1.0'])
    try:
        assert warn_unknown_parameters(node) == ['k_nn_m_s', 'lattitude_deg', 'methd']
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_unknown_parameter_warning_from_the_executable(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters:\n    lattitude_deg: 60.0\n')
    env = dict(os.environ, RCUTILS_LOGGING_MIN_SEVERITY='WARN')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'gyrocompass_ros.nodes.platform_simulator', '--ros-args',
         '--params-file', str(params), '-p', 'duration_s:=1.0'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = ''
    try:
        deadline = time.monotonic() + 20
        while 'unknown parameter' not in line and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    assert "unknown parameter 'lattitude_deg'" in line
    assert 'lattitude_deg' not in err and proc.returncode == 0, err


# ---------------------------------------------------------------------------------- launch
class _Recorded:
    """Stand-in for a launch class: keeps its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_launch(monkeypatch):
    names = {
        'launch': ['LaunchDescription'],
        'launch.actions': ['DeclareLaunchArgument'],
        'launch.conditions': ['IfCondition'],
        'launch.substitutions': ['LaunchConfiguration', 'PathJoinSubstitution', 'PythonExpression'],
        'launch_ros': [],
        'launch_ros.actions': ['Node'],
        'launch_ros.descriptions': ['ParameterValue'],
        'launch_ros.substitutions': ['FindPackageShare'],
    }
    for module, classes in names.items():
        stub = types.ModuleType(module)
        for cls in classes:
            setattr(stub, cls, type(cls, (_Recorded,), {}))
        monkeypatch.setitem(sys.modules, module, stub)


def _evaluate(expression, configuration):
    """The text of a stubbed PythonExpression with the launch arguments filled in."""
    parts = expression.args[0]
    return eval(''.join(configuration[p.args[0]] if isinstance(p, _Recorded) else p
                        for p in parts))


def test_launch_file_starts_a_consistent_run(monkeypatch):
    """The simulator waits for the alignment (and the recorder when recording) on every
    topic; the alignment gets the method argument; the consumers run on sim time."""
    _stub_launch(monkeypatch)
    spec = importlib.util.spec_from_file_location('gc_launch', REPO / 'launch' / 'gyrocompass.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    (entities,) = module.generate_launch_description().args
    arguments = {e.args[0]: e.kwargs for e in entities if type(e).__name__ == 'DeclareLaunchArgument'}
    nodes = {e.kwargs['executable']: e.kwargs for e in entities if type(e).__name__ == 'Node'}
    assert set(arguments) >= {'params_file', 'namespace', 'real_time_factor', 'duration_s',
                              'record', 'method'}
    assert tuple(sorted(arguments['method']['choices'])) == tuple(sorted(METHODS))
    assert set(nodes) == {'platform_simulator', 'alignment', 'recorder'}

    def overrides(exe):
        merged = {}
        for p in nodes[exe]['parameters']:
            if isinstance(p, dict):
                merged.update(p)
        return merged
    assert overrides('alignment')['use_sim_time'] is True
    assert overrides('recorder')['use_sim_time'] is True
    assert overrides('alignment')['method'].args == ('method',)
    wait = overrides('platform_simulator')['wait_for_subscribers']
    assert wait.kwargs['value_type'] is int
    for record, expected in (('true', 2), ('false', 1), ('True', 2)):
        # velocity subscribers: the alignment, and the recorder when it runs
        assert _evaluate(wait.args[0], {'record': record}) == expected
    assert nodes['recorder']['condition'].args[0].args == ('record',)


# ---------------------------------------------------------------------------------- index call
class _FakeIndexClient:
    def __init__(self):
        from rclpy.task import Future
        self.Future = Future
        self.calls, self.removed = [], []

    def service_is_ready(self):
        return True

    def call_async(self, request):
        self.calls.append(self.Future())
        return self.calls[-1]

    def remove_pending_request(self, future):
        self.removed.append(future)


@pytest.mark.ros
def test_a_lost_index_reply_costs_the_reply_timeout_not_a_retry_period(ros_context):
    from std_srvs.srv import Trigger

    from gyrocompass_ros.nodes.alignment import AlignmentNode
    from rclpy.parameter import Parameter

    node = AlignmentNode(context=ros_context, parameter_overrides=[
        Parameter('index_retry_s', value=100.0), Parameter('index_reply_timeout_s', value=2.0),
        Parameter('index_attempts', value=3)])
    try:
        client = node._index_client = _FakeIndexClient()
        est = node.session.estimator = types.SimpleNamespace(elapsed=40.0, first_turn_seen_s=None,
                                                   last_turn_seen_s=None)
        clock, wall = [40.0], [0.0]
        node._clock_s = lambda: clock[0]                   # /clock
        node._wall_s = lambda: wall[0]                     # the wall clock
        node.index.wanted, node.index.wanted_at = True, 40.0
        node._command_index()
        assert len(client.calls) == 1
        est.elapsed = 60.0                                 # a burst of late samples ...
        node._command_index()
        assert len(client.calls) == 1                      # ... but /clock says: not overdue
        clock[0] = 42.0
        node._command_index()                              # at 200x: 2 s of /clock, 10 ms of wall
        assert len(client.calls) == 1                      # ... a reply takes longer: not lost yet
        wall[0] = 2.0
        node._command_index()                              # lost: tried again at once
        assert len(client.calls) == 2 and client.removed == [client.calls[0]]
        assert node.index.attempts == 2 and not node.index.given_up
        client.calls[0].set_result(Trigger.Response(success=False, message='late'))
        node._on_index_reply(client.calls[0], node.session.generation)   # the abandoned one
        assert node.index.call is client.calls[1]
        reply = Trigger.Response(success=True, message='turning')
        client.calls[1].set_result(reply)
        node._on_index_reply(client.calls[1], node.session.generation)
        assert not node.index.wanted and node.index.status == 'commanded: turning'
    finally:
        node.destroy_node()


@pytest.mark.ros
def test_a_turn_seen_after_the_request_counts_as_commanded(ros_context):
    from gyrocompass_ros.nodes.alignment import AlignmentNode

    node = AlignmentNode(context=ros_context)
    try:
        client = node._index_client = _FakeIndexClient()
        est = node.session.estimator = types.SimpleNamespace(elapsed=40.0, first_turn_seen_s=None,
                                                   last_turn_seen_s=None)
        node.index.wanted, node.index.wanted_at = True, 40.0
        node._command_index()
        est.elapsed, est.first_turn_seen_s = 41.0, 40.5           # the reply was lost, the turn runs
        est.last_turn_seen_s = est.first_turn_seen_s
        node._command_index()
        assert len(client.calls) == 1 and not node.index.wanted
        assert node.index.status.startswith('commanded')
    finally:
        node.destroy_node()
