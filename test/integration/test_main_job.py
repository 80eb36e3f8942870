"""The main job's runs (``main_job.runner.run_method``), short: what a run received, by
either observer.  Recorded, the recorder is the run's only observer and the report is
read from its bag; without a bag a monitor node subscribes.  Both must see every
message and give the same report."""
import pytest

pytest.importorskip('rclpy')
pytestmark = pytest.mark.ros

from gyrocompass_ros.contract import HEADING_TOPIC, TRUTH_HEADING_TOPIC  # noqa: E402
from gyrocompass_ros.main_job import runner  # noqa: E402
from gyrocompass_ros.main_job.monitor import RecordedRun, RunMonitor  # noqa: E402
from gyrocompass_ros.main_job.report import run_table  # noqa: E402


def _run(context, bag):
    options = runner.DemoOptions(duration_s=60.0, margin_s=0.0, methods=('kalman_two_position',))
    result, nodes = runner.run_method(context, options, 'kalman_two_position', bag)
    try:
        return result, nodes.monitor, dict(nodes.simulator.published)
    finally:
        nodes.destroy()


def test_a_recorded_run_reports_from_its_bag_as_a_monitored_one(ros_context, tmp_path):
    recorded, from_bag, published = _run(ros_context, tmp_path / 'bag')
    monitored, from_node, _ = _run(ros_context, None)
    assert isinstance(from_bag, RecordedRun) and isinstance(from_node, RunMonitor)
    for result in (recorded, monitored):
        assert result.finished and sum(result.lost.values()) == 0, result.lost
        assert result.start_s > 0 and result.real_time_factor > 0
    assert '0 missing' in recorded.bag
    for observed in (from_bag, from_node):
        received = observed.received()
        assert all(received[t] == n for t, n in published.items()), (received, published)
        assert observed.diagnostics and len(observed.records[HEADING_TOPIC].stamps) == 120
        assert [row['t'] for row in run_table(observed, 30.0)] == [0.0, 30.0, 60.0]
    # the simulation is the same in both runs: so is the truth, decoded from the bag or taken
    assert from_bag.records[TRUTH_HEADING_TOPIC].values == from_node.records[TRUTH_HEADING_TOPIC].values
