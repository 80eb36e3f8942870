"""Each node's whole life, as its executable, over real DDS (issue 18).

Every node runs as its own process (``python -m gyrocompass_ros.nodes.<node>``, the
``main`` a robot runs) on the test's domain and private namespace; the test drives it
from nodes bound to the test's rclpy Context.  Its inputs stop, resume and stop again,
its clock jumps back and forward (and a ``/clock`` message rclpy cannot read arrives),
a peer goes away and comes back; then SIGINT.  At every stage the node must still run
and say so (its log lines, ``/diagnostics`` for the alignment), and in the end exit 0
with no traceback.  The node's own logger runs at DEBUG so that every log call registers
its call site with rclpy (issue 18's crash: one call site, two severities).  All waits
are deadlines on something observable.
"""
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from conftest import Feeder, create_matched_publisher, diag_values, spin_until

rclpy = pytest.importorskip('rclpy')

from builtin_interfaces.msg import Time as TimeMsg  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import Vector3Stamped  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from gyrocompass_ros.core.params import PlatformParams  # noqa: E402
from gyrocompass_ros.core.platform import PlatformModel  # noqa: E402
from gyrocompass_ros.nodes.qos import sensor_qos  # noqa: E402

pytestmark = pytest.mark.ros
START_S = 30.0          # a process's start (imports, node, discovery) on a loaded machine
STOP_S = 20.0


class NodeProcess:
    """A node executable on the test's domain id and namespace; what it prints is collected."""

    def __init__(self, module, context, where, params, cwd):
        ns = where['namespace']
        remaps = where['cli_args'][1:]               # '-r', '/clock:=...', '-r', ...
        self.name = module
        args = [f'{k}:={v}' for k, v in params.items()]
        self.command = [sys.executable, '-m', f'gyrocompass_ros.nodes.{module}', '--ros-args',
                        '-r', f'__ns:={ns}', *remaps, '--log-level', f'{ns[1:]}.{self.name}:=debug',
                        *[a for p in args for a in ('-p', p)]]
        env = dict(os.environ, ROS_DOMAIN_ID=str(context.get_domain_id()),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        env.pop('RCUTILS_LOGGING_MIN_SEVERITY', None)
        self.proc = subprocess.Popen(self.command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, env=env, cwd=cwd)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def text(self) -> str:
        return ''.join(self.lines)

    def count(self, text: str) -> int:
        return sum(text in line for line in list(self.lines))

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_for(self, executor, text, timeout_s, times=1):
        """Spin until the node has logged ``text`` ``times`` times; it must stay alive."""
        ok = spin_until(executor, lambda: self.count(text) >= times or not self.alive(), timeout_s)
        assert self.alive(), f'{self.name} ended (status {self.proc.returncode}):\n{self.text[-3000:]}'
        assert ok, f'{self.name} never logged {text!r} x{times}:\n{self.text[-3000:]}'

    def wait_for_once(self, executor, text, timeout_s):
        """Spin until ``text`` is logged or ``timeout_s`` passed (a poll of ``send_until``)."""
        spin_until(executor, lambda: self.count(text) >= 1 or not self.alive(), timeout_s)

    def interrupt(self):
        """SIGINT; the exit status and everything it printed."""
        assert self.alive(), f'{self.name} ended before SIGINT:\n{self.text[-3000:]}'
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=STOP_S)
        finally:
            self.proc.kill()
        self._reader.join(timeout=5.0)
        return self.proc.returncode, self.text

    def kill(self):
        if self.alive():
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def start(ros_context, private_ns, tmp_path):
    """start(module, **params) -> NodeProcess; killed after the test if still running."""
    procs = []

    def make(module, **params):
        proc = NodeProcess(module, ros_context, private_ns, params, tmp_path)
        procs.append(proc)
        return proc
    yield make
    for proc in procs:
        proc.kill()


def send_until(executor, proc, send, text, timeout_s=10.0):
    """``send()`` until the node logs ``text``: a node that publishes /clock itself (the
    simulator, the player) overwrites a foreign /clock in its time source's one-message
    queue, so one message may never be taken."""
    deadline = time.monotonic() + timeout_s
    while proc.count(text) == 0:
        assert time.monotonic() < deadline, f'{proc.name} never logged {text!r}'
        send()
        proc.wait_for_once(executor, text, 0.2)
    proc.wait_for(executor, text, 0.0)


def assert_clean_exit(proc):
    status, text = proc.interrupt()
    assert status == 0, text[-3000:]
    assert 'Traceback' not in text and 'ValueError' not in text, text[-3000:]
    return text


# ---------------------------------------------------------------------------- alignment
class LifeFeeder(Feeder):
    """The platform for the alignment (test_alignment_node's feeder); ``platform/index``
    is served only after :meth:`serve_index` (a peer that can be away)."""

    def __init__(self, context, where):
        super().__init__(context, where)
        (index,) = [s for s in self.services if s.srv_name == 'platform/index']
        self.destroy_service(index)                   # served only when asked
        self._index = None

    def serve_index(self, on: bool):
        if on and self._index is None:
            self._index = self.create_service(Trigger, 'platform/index', self._on_index)
        elif not on and self._index is not None:
            self.destroy_service(self._index)
            self._index = None

    def feed(self, executor, n, chunk=10):
        """Publish ``n`` model samples in chunks; each chunk is taken before the next is sent
        (every sample used gives one gyro_drift message; the chunk's last, held by the input
        gate until the next sample comes, is used once the inputs are quiet for hold_wall_s)."""
        for i in range(0, n, chunk):
            want = len(self.drifts) + min(chunk, n - i)
            for _ in range(min(chunk, n - i)):
                self.publish_model()
            assert spin_until(executor, lambda: len(self.drifts) >= want, 20.0), \
                f'samples not taken ({len(self.drifts)} of {want})'

    def start(self, executor, timeout_s=START_S):
        """Publish samples one at a time until the node takes one: a writer matches its
        readers before they match it, and what it sends meanwhile a volatile reader never
        gets (the node starts at a later stamp then, as it may)."""
        deadline = time.monotonic() + timeout_s
        while not self.drifts:
            assert time.monotonic() < deadline, 'the node takes no sample'
            self.publish_model()
            spin_until(executor, lambda: self.drifts, 1.0)

    def status(self):
        (status,) = [s for s in self.diags[-1].status if s.name == 'alignment']
        return status


def wait_status(executor, feeder, proc, predicate, timeout_s=15.0):
    ok = spin_until(executor, lambda: feeder.diags and predicate(feeder.status())
                    or not proc.alive(), timeout_s)
    assert proc.alive(), f'alignment ended:\n{proc.text[-3000:]}'
    last = feeder.status() if feeder.diags else None
    assert ok, (last and (last.level, last.message, {kv.key: kv.value for kv in last.values}),
                proc.text[-3000:])
    return feeder.status()


def level(status):
    return status.level if isinstance(status.level, int) else status.level[0]


def test_alignment_life(start, ros_context, executor, private_ns):
    """Inputs before a result stop (ERROR stale) and come back; the platform/index server
    is away when the turn is due (retried) and comes back; aligned; the inputs stop after
    the result (WARN inputs stopped: the crash of issue 18 happened here); /clock jumps
    forward (a gap: restart) and back (restart); the clock stops while the inputs go on
    (refused as ahead of the clock, reported); a negative /clock is refused; SIGINT."""
    feeder = LifeFeeder(ros_context, private_ns)
    executor.add_node(feeder)
    proc = start('alignment', use_sim_time='true', method='kalman_two_position',
                 stale_wall_timeout_s=1.0, stale_timeout_s=1000.0, index_retry_s=5.0)
    assert spin_until(executor, lambda: all(m.count >= 1 for m in feeder.matched), START_S), \
        proc.text[-3000:]
    proc.wait_for(executor, 'alignment by kalman_two_position', START_S)

    feeder.start(executor)
    feeder.feed(executor, 10)                                 # .. about 5 s
    wait_status(executor, feeder, proc, lambda s: 'aligning' in s.message)
    # inputs stop before a result: ERROR stale, logged as an error
    st = wait_status(executor, feeder, proc, lambda s: s.message.startswith('stale'))
    assert level(st) == DiagnosticStatus.ERROR[0]
    proc.wait_for(executor, 'is stale', 5.0)
    # they resume; the turn is due at 40 s with nobody serving platform/index
    feeder.feed(executor, int(round((39.5 - feeder.model.t) / 0.5)) + 1)   # .. 39.5 s
    proc.wait_for(executor, 'is back', 5.0)
    while proc.count('not available') == 0:                 # 40 s after its first sample
        assert feeder.model.t < 60.0, 'the turn was never wanted'
        feeder.feed(executor, 1, chunk=1)
        proc.wait_for_once(executor, 'not available', 0.2)
    feeder.serve_index(True)                                  # the peer is back
    feeder.feed(executor, 20)                                 # the retry at 45 s is served
    assert feeder.index_calls == 1
    while diag_values(feeder.diags[-1]).get('result') != 'aligned':
        assert feeder.model.t < 120.0, feeder.status().message
        feeder.feed(executor, 10)
    wait_status(executor, feeder, proc, lambda s: level(s) == DiagnosticStatus.OK[0])
    # inputs stop after the result: WARN, the result stands (issue 18's crash)
    st = wait_status(executor, feeder, proc, lambda s: s.message.startswith('inputs stopped'))
    assert level(st) == DiagnosticStatus.WARN[0] and diag_values(feeder.diags[-1])['result'] == 'aligned'
    proc.wait_for(executor, 'is stopped', 5.0)

    # /clock jumps forward 60 s and the inputs resume there: a gap, the alignment restarts
    feeder.model.step(120)
    ahead = feeder.model.t
    feeder.pubs['/clock'].publish(Clock(clock=TimeMsg(sec=int(ahead), nanosec=int(ahead % 1 * 1e9))))
    assert spin_until(executor, lambda: feeder.diags[-1].header.stamp.sec >= int(ahead), 10.0), \
        'the node clock did not jump forward'
    feeder.feed(executor, 4, chunk=1)
    proc.wait_for(executor, 'a gap of', 5.0)
    wait_status(executor, feeder, proc, lambda s: s.message.startswith('aligning')
                and 'gap' in {kv.key: kv.value for kv in s.values}['last_restart'])
    # /clock jumps back to 0 (the platform restarted): the alignment restarts from it
    feeder.model = PlatformModel(PlatformParams())
    feeder.pubs['/clock'].publish(Clock(clock=TimeMsg(sec=0)))
    proc.wait_for(executor, 'jumped back', 10.0)
    seen = len(feeder.diags)
    feeder.feed(executor, 10)
    # the new run takes its samples from t = 0 (a diagnostics message counts them all)
    assert spin_until(executor, lambda: any(
        diag_values(d)['samples'] in ('9', '10') and diag_values(d)['phase'] == 'position1'
        for d in feeder.diags[seen:]), 10.0), [diag_values(d)['samples'] for d in feeder.diags[seen:]]
    # the clock stops while the inputs go on (5.0 .. 9.5 s): beyond max_future_s (2 s) ahead
    # of the last /clock (4.5 s) the messages are refused, and the node says so
    for _ in range(10):
        s = feeder.model.sample()
        feeder.publish(s.t, tilt=s.tilt[0], velocity=s.velocity[0],
                       gimbal=(s.gimbal_angle[0], s.gimbal_rate[0]), clock=False)
        feeder.model.step()
    proc.wait_for(executor, 'ahead of the clock', 10.0)
    wait_status(executor, feeder, proc, lambda s: diag_values(feeder.diags[-1])['rejected_future']
                == '18')                                    # 7.0 .. 9.5 s, three topics each
    feeder.feed(executor, 4, chunk=1)                         # the clock is back: taken again
    # a /clock rclpy cannot read (negative), and the inputs stop again
    feeder.pubs['/clock'].publish(Clock(clock=TimeMsg(sec=-1)))
    proc.wait_for(executor, '/clock message at -1 s 0 ns refused', 10.0)
    wait_status(executor, feeder, proc, lambda s: s.message.startswith('stale'))
    text = assert_clean_exit(proc)
    assert text.count('is stale') >= 3 and text.count('is stopped') == 3


# ---------------------------------------------------------------------------- simulator
class Watcher(Node):
    """Subscribes the simulator's velocity topic (and /clock) when asked; keeps the stamps."""

    def __init__(self, context, where):
        super().__init__('watcher', context=context, **where)
        self.stamps: list[float] = []
        self._subs = []
        self.clock_pub, self.clock_matched = create_matched_publisher(self, Clock, '/clock',
                                                                      sensor_qos())

    def subscribe(self, on: bool):
        if on and not self._subs:
            self._subs = [self.create_subscription(Vector3Stamped, 'platform/integrator_velocity',
                                                   self._on_velocity, sensor_qos())]
        elif not on:
            for sub in self._subs:
                self.destroy_subscription(sub)
            self._subs = []

    def _on_velocity(self, msg):
        self.stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    def send_clock(self, sec):
        self.clock_pub.publish(Clock(clock=TimeMsg(sec=sec)))


def call(executor, node, name, timeout_s=10.0):
    client = node.create_client(Trigger, name)
    assert spin_until(executor, client.service_is_ready, timeout_s), f'{name} not available'
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, timeout_s), f'{name}: no reply'
    node.destroy_client(client)
    return future.result()


def test_simulator_life(start, ros_context, executor, private_ns):
    """The simulator waits for its subscriber, loses it (warned; it steps on), gets it back
    and loses it again; sim/reset sends its clock back to 0; on use_sim_time (a params
    file under /** sets it for every node) a foreign /clock jumps forward, back and to a
    negative time without effect on its stepping; platform/index; SIGINT."""
    watcher = Watcher(ros_context, private_ns)
    executor.add_node(watcher)
    proc = start('platform_simulator', use_sim_time='true', real_time_factor=20.0,
                 wait_for_subscribers=1)
    proc.wait_for(executor, 'platform at latitude', START_S)
    watcher.subscribe(True)
    proc.wait_for(executor, 'subscribers matched', START_S)
    assert spin_until(executor, lambda: len(watcher.stamps) >= 10, 10.0)
    assert watcher.stamps[0] == 0.0                      # it waited: the first sample arrived

    watcher.subscribe(False)                             # the peer goes away
    proc.wait_for(executor, 'no subscriber left on', 10.0)
    gone_at = watcher.stamps[-1]
    watcher.subscribe(True)                              # ... comes back
    proc.wait_for(executor, 'subscribers changed', 10.0)
    assert spin_until(executor, lambda: len(watcher.stamps) > 0 and watcher.stamps[-1] > gone_at + 5.0,
                      10.0), 'the simulator did not step on without its subscriber'
    # a foreign /clock jumps forward, back and to a time rclpy cannot read
    assert spin_until(executor, lambda: watcher.clock_matched.count >= 1, 10.0)  # its time source
    for sec in (1_000_000, 3):
        watcher.send_clock(sec)
    send_until(executor, proc, lambda: watcher.send_clock(-1), '/clock message at -1 s 0 ns refused')
    n = len(watcher.stamps)
    assert spin_until(executor, lambda: len(watcher.stamps) >= n + 10, 10.0)
    tail = watcher.stamps[n - 1:]
    assert all(b == a + 0.5 for a, b in zip(tail, tail[1:])), 'its own time went on in steps'
    # its own clock jumps back: sim/reset
    assert call(executor, watcher, 'sim/reset').success
    assert spin_until(executor, lambda: watcher.stamps[-1] < 5.0, 10.0)
    assert call(executor, watcher, 'platform/index').success
    watcher.subscribe(False)                             # gone again
    proc.wait_for(executor, 'no subscriber left on', 10.0, times=2)
    text = assert_clean_exit(proc)
    assert 'sim/reset: restarted at t = 0' in text and 'platform/index: turning' in text


# ---------------------------------------------------------------------------- recorder
class Source(Node):
    """A tilt publisher that can go away, and a /clock publisher."""

    def __init__(self, context, where):
        super().__init__('source', context=context, **where)
        self.clock_pub, self.clock_matched = create_matched_publisher(self, Clock, '/clock',
                                                                      sensor_qos())
        self.pub = self.matched = None
        self.sent = 0

    def publisher(self, on: bool):
        if on and self.pub is None:
            self.pub, self.matched = create_matched_publisher(self, Vector3Stamped, 'platform/tilt',
                                                              sensor_qos())
        elif not on and self.pub is not None:
            self.destroy_publisher(self.pub)
            self.pub = None

    def send(self, n, clock_s):
        """/clock at ``clock_s``, acknowledged by the recorder's /clock recording (its time
        source, in the same process, has it then too: a best-effort subscription of depth
        1, which a burst of clocks would overwrite), then ``n`` tilt messages, x = their
        number.  An acknowledgement waits for a heartbeat: up to 3 s."""
        self.clock_pub.publish(Clock(clock=TimeMsg(sec=int(clock_s), nanosec=int(clock_s % 1 * 1e9))))
        assert self.clock_pub.wait_for_all_acked(Duration(seconds=10.0))
        for _ in range(n):
            msg = Vector3Stamped()
            msg.header.frame_id = 'platform'
            msg.vector.x = float(self.sent)
            self.sent += 1
            self.pub.publish(msg)

    def gone(self):
        """The publisher goes away once the recorder has everything it sent."""
        assert self.pub.wait_for_all_acked(Duration(seconds=10.0))
        self.publisher(False)


def test_recorder_life(start, ros_context, executor, private_ns, tmp_path):
    """The recorded topic's publisher comes, goes (reported; the recorder runs on), comes
    back (recorded again), and so on three times; on sim time /clock jumps back (100 s to
    0.5 s) and forward (to 5000 s) between them and once to a negative time; SIGINT
    finalises the bag with every message, stamped with the recorder's clock."""
    from gyrocompass_ros.bag import BagReader

    source = Source(ros_context, private_ns)
    executor.add_node(source)
    source.publisher(True)
    bag = tmp_path / 'bag'
    proc = start('recorder', use_sim_time='true', output_dir=str(bag),
                 topics="['platform/tilt', '/clock']", flush_period_s=0.1, discovery_period_s=0.1)
    topic = f"{private_ns['namespace']}/platform/tilt"
    proc.wait_for(executor, f"'{topic}': 1 publisher(s) matched", START_S)   # its side too
    assert spin_until(executor, lambda: source.matched.count >= 1
                      and source.clock_matched.count >= 2, 10.0)   # the recorder and its clock
    for k, clock_s in enumerate((100.0, 0.5, 5000.0)):  # the clock jumps back, then forward
        if k:
            source.publisher(True)
            proc.wait_for(executor, f"'{topic}' has a publisher again", 10.0, times=k)
            assert spin_until(executor, lambda: source.matched.count >= 1, 10.0)
        source.send(5 if k else 10, clock_s)
        source.gone()
        proc.wait_for(executor, f"'{topic}' has no publisher left after", 10.0, times=k + 1)
    source.clock_pub.publish(Clock(clock=TimeMsg(sec=-1)))
    proc.wait_for(executor, '/clock message at -1 s 0 ns refused', 10.0)
    text = assert_clean_exit(proc)
    assert f'{topic}: 20)' in text                       # the count at closing

    reader = BagReader(bag)
    try:
        got = list(reader.messages([topic]))
    finally:
        reader.close()
    # in the order sent (the bag reads in log-time order): x is each message's number
    got.sort(key=lambda m: deserialize_message(m.rawdata, Vector3Stamped).vector.x)
    assert [deserialize_message(m.rawdata, Vector3Stamped).vector.x for m in got] == list(range(20))
    times = [m.timestamp_ns * 1e-9 for m in got]
    assert times == [100.0] * 10 + [0.5] * 5 + [5000.0] * 5


# ---------------------------------------------------------------------------- player
def write_bag(path, topic, n=50, spacing_ns=20_000_000):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from gyrocompass_ros.bag import BagWriter
    from gyrocompass_ros.nodes.recorder import qos_to_dict

    qos = qos_to_dict(QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    with BagWriter(path) as writer:
        writer.add_topic(topic, 'std_msgs/msg/Float64', offered_qos_profiles=[qos])
        for i in range(n):
            data = serialize_message(Float64(data=float(i)))
            writer.write(topic, 1_000_000_000 + i * spacing_ns, data)


class Listener(Node):
    def __init__(self, context, where, topic):
        super().__init__('listener', context=context, **where)
        self.topic, self.values, self._sub = topic, [], None
        self.clock_pub, self.clock_matched = create_matched_publisher(self, Clock, '/clock',
                                                                      sensor_qos())

    def subscribe(self, on: bool):
        if on and self._sub is None:
            self._sub = self.create_subscription(Float64, self.topic,
                                                 lambda m: self.values.append(m.data), 1000)
        elif not on and self._sub is not None:
            self.destroy_subscription(self._sub)
            self._sub = None


def test_player_life(start, ros_context, executor, private_ns, tmp_path):
    """The player loops a 1-s bag with /clock on sim time, so its own clock jumps back at
    every pass; its subscriber goes, comes back and goes (it plays on); a foreign /clock
    jumps forward and to a negative time; SIGINT."""
    topic = f"{private_ns['namespace']}/x"
    write_bag(tmp_path / 'bag', topic)
    listener = Listener(ros_context, private_ns, topic)
    executor.add_node(listener)
    listener.subscribe(True)
    proc = start('player', bag=str(tmp_path / 'bag'), loop='true', publish_clock='true',
                 use_sim_time='true', wait_for_subscribers=1)
    proc.wait_for(executor, 'playing', START_S)
    assert spin_until(executor, lambda: len(listener.values) >= 60, 10.0)   # a pass and more
    proc.wait_for(executor, 'looping', 10.0)
    listener.subscribe(False)
    loops = proc.count('looping')
    proc.wait_for(executor, 'looping', 10.0, times=loops + 2)   # it plays on, alone
    n = len(listener.values)
    listener.subscribe(True)
    assert spin_until(executor, lambda: len(listener.values) >= n + 60, 10.0)
    assert spin_until(executor, lambda: listener.clock_matched.count >= 1, 10.0)
    listener.clock_pub.publish(Clock(clock=TimeMsg(sec=1_000_000)))
    send_until(executor, proc, lambda: listener.clock_pub.publish(Clock(clock=TimeMsg(sec=-1))),
               '/clock message at -1 s 0 ns refused')
    listener.subscribe(False)
    loops = proc.count('looping')
    proc.wait_for(executor, 'looping', 10.0, times=loops + 2)
    assert_clean_exit(proc)
