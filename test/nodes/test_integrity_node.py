"""Integrity faults through the alignment node over real DDS (DESIGN.md §7).

The feeder of ``test_alignment_node`` plays the platform sample by sample; every heading
the node publishes is checked against the model's truth at its stamp: no published
heading may be off by more than 4 of its own published sigmas.
"""
import math

import numpy as np
import pytest

from conftest import spin_until
from test_alignment_node import diag_values, q_heading, rig, seconds, wait_diag  # noqa: F401 (rig)

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402

from gyrocompass_ros.core.angles import wrap_pi  # noqa: E402

pytestmark = pytest.mark.ros


class Truth(dict):
    """Stamp [ns] -> true vehicle heading [rad] of every sample published."""

    def publish(self, executor, node, feeder, n, skip=0, **kwargs):
        """Publish ``n`` samples (each once the node has taken the previous one; after
        ``skip`` model steps nobody publishes: a gap)."""
        for _ in range(skip):
            feeder.model.step()
        for _ in range(n):
            before = node.samples + node.restarts
            s = feeder.publish_model(**kwargs)
            self[round(s.t * 1e9)] = float(s.vehicle_heading[0])
            assert spin_until(executor, lambda: node.samples + node.restarts > before
                              or node.rejected_samples, 20.0), 'sample not taken'
        return s


def misleading(feeder, truth) -> list:
    """(stamp, error, sigma) of every published heading off by more than 4 sigma."""
    out = []
    for m in feeder.headings:
        t = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        err = float(wrap_pi(q_heading(m) - truth[t]))
        sigma = math.sqrt(m.orientation_covariance[8])
        if abs(err) > 4 * sigma:
            out.append((t * 1e-9, math.degrees(err), math.degrees(sigma)))
    return out


def settle(executor, feeder, n):
    assert spin_until(executor, lambda: len(feeder.headings) >= n, 20.0), len(feeder.headings)


def test_start_in_the_turned_position(rig, executor):
    """The platform turned before the alignment starts: the node takes the position from
    the gimbal, turns back itself and aligns; nothing published is misleading."""
    node, feeder = rig({'method': 'kalman_two_position'})
    feeder.model.command_index()
    feeder.model.step(int(60.0 / 0.5))                   # at rest in the turned position
    truth = Truth()
    last = truth.publish(executor, node, feeder, 260)     # 130 s: turn back at 40 s
    settle(executor, feeder, 259)
    assert feeder.index_calls == 1 and node.aligned
    assert misleading(feeder, truth) == []
    assert abs(math.degrees(wrap_pi(node.heading - last.vehicle_heading[0]))) < 0.3
    assert node.estimator.position % (2 * math.pi) == pytest.approx(0.0)


def test_restart_after_the_turn(rig, executor):
    """A restart in the turned position re-aligns through a second turn (back), never
    confidently wrong in between."""
    node, feeder = rig({'method': 'kalman_two_position'})
    truth = Truth()
    truth.publish(executor, node, feeder, 200)
    assert node.aligned
    node.restart('test')
    truth.publish(executor, node, feeder, 240)
    settle(executor, feeder, 438)
    assert feeder.index_calls == 2 and node.aligned and node.restarts == 1
    assert misleading(feeder, truth) == []


def test_missing_samples_are_bridged_and_reported(rig, executor):
    """Three samples lost after the alignment: the estimator propagates over the real
    interval; /diagnostics counts the gap and says WARN (degraded) for a while, then OK."""
    node, feeder = rig({'method': 'kalman_two_position'})
    truth = Truth()
    truth.publish(executor, node, feeder, 160)
    truth.publish(executor, node, feeder, 4, skip=3)
    assert node.gate.gaps == 1 and node.gate.missing == 3
    d = wait_diag(executor, feeder, lambda m: diag_values(m)['gaps'] == '1')
    assert d.status[0].level == DiagnosticStatus.WARN and 'degraded' in d.status[0].message
    truth.publish(executor, node, feeder, 80)             # 40 s later: OK again
    wait_diag(executor, feeder, lambda m: m.status[0].level == DiagnosticStatus.OK
              and diag_values(m)['stamp_s'] == f'{node.last_stamp_s:.1f}')
    settle(executor, feeder, 160 + 4 + 80 - 1)
    assert misleading(feeder, truth) == []
    assert node.estimator.restarts == 0


def test_outlier_is_rejected_by_the_innovation_gate(rig, executor):
    """A tilt 500 sigma off (plausible, but not this platform's) is not used; it is
    counted as 'innovation' and the heading is unharmed."""
    node, feeder = rig({'method': 'kalman_two_position'})
    truth = Truth()
    truth.publish(executor, node, feeder, 160)
    s = feeder.model.sample()
    truth.publish(executor, node, feeder, 1, tilt=s.tilt[0] + 5e-4)
    assert node.rejected['innovation'] >= 1
    assert abs(math.degrees(wrap_pi(node.heading - s.vehicle_heading[0]))) < 0.1
    truth.publish(executor, node, feeder, 20)
    settle(executor, feeder, 180)
    assert misleading(feeder, truth) == []
    d = wait_diag(executor, feeder, lambda m: int(diag_values(m)['rejected_innovation']) >= 1)
    assert d.status[0].level == DiagnosticStatus.WARN


def test_stream_stopping_after_the_result_is_a_warning_not_an_error(rig, executor):
    """A finite simulation ends: the inputs stop after the alignment is aligned.  The
    status is WARN 'inputs stopped' with the result kept, not ERROR 'stale'."""
    node, feeder = rig({'method': 'kalman_two_position', 'stale_timeout_s': 2.0,
                        'stale_wall_timeout_s': 1.0})
    truth = Truth()
    truth.publish(executor, node, feeder, 160)
    assert node.aligned
    d = wait_diag(executor, feeder, lambda m: 'inputs stopped' in m.status[0].message, 10.0)
    assert d.status[0].level == DiagnosticStatus.WARN
    assert diag_values(d)['result'] == 'aligned'


def test_unaligned_stream_stopping_is_an_error(rig, executor):
    """Before a result, a stopped input is ERROR 'stale'."""
    node, feeder = rig({'method': 'kalman_two_position', 'stale_wall_timeout_s': 1.0})
    truth = Truth()
    truth.publish(executor, node, feeder, 20)
    d = wait_diag(executor, feeder, lambda m: 'stale' in m.status[0].message, 10.0)
    assert d.status[0].level == DiagnosticStatus.ERROR
    assert np.isfinite(node.estimator.azimuth_sigma[0])
    assert not seconds(feeder.headings[-1].header.stamp) > 10.0
