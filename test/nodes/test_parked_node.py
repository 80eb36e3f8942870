"""The parked model through the alignment node over real DDS: a vehicle that turns during
the alignment gives WARN and a restart, never a confident heading across the change."""
import math

import pytest

from conftest import spin_until
from test_alignment_node import diag_values, rig  # noqa: F401 (rig)
from test_integrity_node import misleading

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402

from gyrocompass_ros.core.angles import wrap_pi  # noqa: E402

pytestmark = pytest.mark.ros


class Truth(dict):
    """Stamp [ns] -> true vehicle heading [rad] of every sample published (each once the node
    has taken the previous one, whatever the estimator restarts in between)."""

    def publish(self, executor, node, feeder, n):
        for _ in range(n):
            s = feeder.publish_model()
            self[round(s.t * 1e9)] = float(s.vehicle_heading[0])
            assert spin_until(executor, lambda: node.last_stamp_s >= s.t - 1e-9, 20.0), 'sample not taken'
        return s


@pytest.mark.parametrize('rate_deg_s', [1.0, 5.0])
def test_a_vehicle_turn_of_5_deg_restarts_and_aligns_again(rig, executor, rate_deg_s):
    """5 deg at 300 s, slowly (the parked model's windows see it) and at the slew rate (taken
    for a turn nobody asked for: heading unknown, then the gimbal reads another position):
    WARN and a restart, 0 misleading headings, aligned again within 0.3 deg."""
    node, feeder = rig({'method': 'kalman_two_position'}, heading_change_deg=5.0, heading_change_time_s=300.0,
                       heading_change_rate_deg_s=rate_deg_s)
    truth = Truth()
    truth.publish(executor, node, feeder, 580)                  # 290 s: aligned, parked
    assert node.aligned and node.restarts == 0
    truth.publish(executor, node, feeder, 120)                  # to 350 s: the change at 300 s
    assert node.estimator.restarts >= 1
    warn = [d for d in feeder.diags
            if [s.level for s in d.status if s.name == 'alignment'] == [DiagnosticStatus.WARN]
            and int(diag_values(d)['estimator_restarts']) >= 1]
    assert warn, 'no WARN after the restart'
    last = truth.publish(executor, node, feeder, 300)           # to 500 s: aligned again
    stamp = round(last.t * 1e9)
    assert spin_until(executor, lambda: feeder.headings and feeder.headings[-1].header.stamp.sec * 10 ** 9
                      + feeder.headings[-1].header.stamp.nanosec == stamp, 20.0), 'last heading not published'
    assert misleading(feeder, truth) == []
    assert node.aligned
    assert abs(math.degrees(wrap_pi(node.heading - last.vehicle_heading[0]))) < 0.3
