"""Every node stops cleanly on SIGINT/SIGTERM at any moment (issue 13): exit status 0 and
no traceback, whatever timer or callback is in flight.

Each node is started as its own process, busy on purpose (the simulator at 1000x with a
small step so a tick is always running, the alignment publishing diagnostics every
10 ms, the recorder discovering and flushing every 10 ms, the player looping a bag at
1000x with /clock), and stopped at a random moment after it reported that it runs.
Before the fix, rclpy's signal handler shut the context down under a running timer:
``RCLError: Failed to publish: publisher's context is invalid``, exit 1.
"""
import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from conftest import next_domain_id

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

SEED = 13
PARALLEL = 2            # processes at once (a 2-core machine)
READY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 20.0


def stop_at_random(command, ready_text, delay_s, signum, cwd):
    """Start ``command``, wait for ``ready_text`` on stderr, wait ``delay_s``, send
    ``signum``; return (exit status, everything it printed)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()),
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=cwd)
    seen = []
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            seen.append(line)
            if ready_text in line:
                break
        else:
            raise AssertionError(f'{command[2]} never said {ready_text!r}')
        time.sleep(delay_s)      # the random moment of the stop, not a synchronisation
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=STOP_TIMEOUT_S)
    finally:
        proc.kill()
    return proc.returncode, ''.join(seen) + err + out


def stress(command, ready_text, stops, tmp_path, max_delay_s=0.4):
    rng = random.Random(SEED)
    plan = [(rng.uniform(0.0, max_delay_s), (signal.SIGINT, signal.SIGTERM)[i % 2], i)
            for i in range(stops)]

    def one(item):
        delay, signum, i = item
        cwd = tmp_path / f'run{i}'
        cwd.mkdir()
        return (delay, signum.name) + stop_at_random(
            [c.replace('{cwd}', str(cwd)) for c in command], ready_text, delay, signum, cwd)

    with ThreadPoolExecutor(PARALLEL) as pool:
        results = list(pool.map(one, plan))
    bad = [(d, s, rc, text[-2000:]) for d, s, rc, text in results
           if rc != 0 or 'Traceback' in text or 'RCLError' in text]
    assert not bad, bad


def node(module, *ros_args):
    return [sys.executable, '-m', f'gyrocompass_ros.nodes.{module}', '--ros-args', *ros_args]


def test_simulator_stops_cleanly_at_1000x(tmp_path):
    stress(node('platform_simulator', '-p', 'real_time_factor:=1000.0', '-p', 'step_s:=0.01'),
           'platform at latitude', 20, tmp_path)


def test_alignment_stops_cleanly(tmp_path):
    stress(node('alignment', '-p', 'diagnostics_period_s:=0.01'), 'alignment by', 6, tmp_path)


def test_recorder_stops_cleanly(tmp_path):
    stress(node('recorder', '-p', 'output_dir:={cwd}/bag', '-p', 'flush_period_s:=0.01',
                '-p', 'discovery_period_s:=0.01'), 'recording into', 6, tmp_path)


@pytest.fixture
def small_bag(tmp_path):
    from gyrocompass_ros.bag import BagWriter
    from gyrocompass_ros.nodes.recorder import qos_to_dict
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    path = tmp_path / 'bag'
    qos = qos_to_dict(QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    with BagWriter(path) as writer:
        writer.add_topic('/x', 'std_msgs/msg/Float64', offered_qos_profiles=[qos])
        for i in range(200):
            writer.write('/x', i * 10_000_000, b'\x00\x01\x00\x00' + bytes(8))
    return path


def test_player_stops_cleanly(tmp_path, small_bag):
    runs = tmp_path / 'runs'
    runs.mkdir()
    stress(node('player', '-p', f'bag:={small_bag}', '-p', 'rate:=1000.0', '-p', 'loop:=true',
                '-p', 'publish_clock:=true'), 'playing', 6, runs)


BLOCKED_CONSTRUCTOR = """
import sys
from rclpy.node import Node
from gyrocompass_ros.nodes.lifecycle import run_node

class Blocked(Node):
    SCHEMAS = ()
    USAGE = 'a node whose constructor blocks in open(), as a FIFO named by a bag made the player'

    def __init__(self):
        super().__init__('blocked')
        print('constructing', file=sys.stderr, flush=True)
        open(sys.argv[1], 'rb')          # a FIFO nobody writes: blocks until a signal ends it

sys.exit(run_node(Blocked, 'blocked'))
"""


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_node_blocked_in_its_constructor_stops_on_the_signal(tmp_path, signum):
    """run_node's guarantee holds before any spin: a constructor blocked in I/O (Python
    retries open() after a handler that only sets a flag) ends at the signal, exit 0."""
    fifo = tmp_path / 'fifo'
    os.mkfifo(fifo)
    rc, text = stop_at_random([sys.executable, '-c', BLOCKED_CONSTRUCTOR, str(fifo)],
                              'constructing', 0.0, signum, tmp_path)
    assert rc == 0 and 'Traceback' not in text, text


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_player_waiting_for_subscribers_stops(tmp_path, small_bag, signum):
    rc, text = stop_at_random(node('player', '-p', f'bag:={small_bag}', '-p', 'wait_for_subscribers:=5'),
                              'waiting for 5 subscriptions', 0.0, signum, tmp_path)
    assert rc == 0 and 'Traceback' not in text, text


def test_a_params_file_that_is_a_fifo_is_one_line(tmp_path):
    """rcl would block opening it (and end with two lines and exit 1 at a signal)."""
    fifo = tmp_path / 'params.yaml'
    os.mkfifo(fifo)
    proc = subprocess.run(node('player', '--params-file', str(fifo)), capture_output=True, text=True,
                          timeout=STOP_TIMEOUT_S, cwd=tmp_path)
    assert proc.returncode == 1
    assert proc.stderr.strip() == f'player: params file {fifo}: not a regular file'
