"""scripts/make_sample_bags.py records on simulation time (issue 10): a fresh small
recording (the committed bags in bags/ are re-recorded by the lead) has receive times
on /clock, so it spans the simulated time and the player at rate 1 is real time."""
import importlib.util
import sys
from pathlib import Path

import pytest

from conftest import next_domain_id

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]


def load_script(monkeypatch):
    spec = importlib.util.spec_from_file_location('make_sample_bags',
                                                  REPO / 'scripts' / 'make_sample_bags.py')
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, 'make_sample_bags', module)     # for its dataclasses
    spec.loader.exec_module(module)
    return module


def test_fresh_recording_has_sim_time_receive_times(tmp_path, monkeypatch):
    from gyrocompass_ros.bag import BagReader

    script = load_script(monkeypatch)
    scenario = script.Scenario('tiny', 'the paper case for 20 s', 20.0, 'kalman_two_position')
    out = tmp_path / 'tiny'
    logs = tmp_path / 'logs'
    logs.mkdir()
    script.record(scenario, out, real_time_factor=20.0, domain_id=next_domain_id(), logs=logs)
    script.check(scenario, out)       # every step of every simulator topic, from t = 0
    with BagReader(out) as bag:
        # receive times are /clock times: the bag spans 20 s (at 20x it took ~1 s of wall
        # time, which is what a wall-clock recorder would have written)
        assert bag.start_ns <= 0.5e9
        assert abs((bag.end_ns - bag.start_ns) * 1e-9 - 20.0) <= 1.0
        for topic in script.SIMULATOR_TOPICS:
            stamps = [(t, m) for *_, t, m in bag.decoded_messages([topic])]
            for t, m in stamps:
                header = m.clock if topic == '/clock' else m.header.stamp
                stamp = header.sec * 10**9 + header.nanosec
                # received no earlier than one step before it was stamped, and not later
                # than the recorder's lag allows on a loaded machine (sim seconds at 20x)
                assert stamp - 0.5e9 - 1 <= t <= stamp + 5e9, (topic, t, stamp)
