"""Integrity faults through the alignment node over real DDS (DESIGN.md §7).

The feeder of ``test_alignment_node`` plays the platform sample by sample; every heading
the node publishes is checked against the model's truth at its stamp: no published
heading may be off by more than 4 of its own published sigmas.
"""
import math

import numpy as np
import pytest

from conftest import diag_values, q_heading, seconds, spin_until, taken, wait_diag

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from gyrocompass_ros.core.angles import wrap_pi  # noqa: E402
from gyrocompass_ros.core.units import DEG  # noqa: E402

pytestmark = pytest.mark.ros


class Truth(dict):
    """Stamp [ns] -> true vehicle heading [rad] of every sample published."""

    def publish(self, executor, node, feeder, n, skip=0, **kwargs):
        """Publish ``n`` samples (each once the node has taken the previous one; after
        ``skip`` model steps nobody publishes: a gap)."""
        for _ in range(skip):
            feeder.model.step()
        for _ in range(n):
            s = feeder.publish_model(**kwargs)
            self[round(s.t * 1e9)] = float(s.vehicle_heading[0])
            assert taken(executor, node, feeder), 'sample not taken'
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
    settle(executor, feeder, 258)                        # the last sample is held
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
    settle(executor, feeder, 436)                        # the sample held at the restart is dropped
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
    settle(executor, feeder, 160 + 4 + 80 - 2)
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
    truth.publish(executor, node, feeder, 1)                     # which uses the outlier's sample
    assert node.rejected['innovation'] >= 1
    assert abs(math.degrees(wrap_pi(node.heading - s.vehicle_heading[0]))) < 0.1
    truth.publish(executor, node, feeder, 19)
    settle(executor, feeder, 179)
    assert misleading(feeder, truth) == []
    d = wait_diag(executor, feeder, lambda m: int(diag_values(m)['rejected_innovation']) >= 1)
    assert d.status[0].level == DiagnosticStatus.WARN


def test_forged_gimbal_messages_give_no_confident_heading(rig, executor):
    """Issue 19 class 5 over DDS, after the result: a gimbal message reading 1 deg off
    that arrives before the real one of its stamp, one stamped 3 steps ahead, and one in a
    foreign frame.  The forged stamps' samples are dropped (no first-come-wins), the
    foreign frame is refused, and no published heading is misleading."""
    node, feeder = rig({'method': 'kalman_two_position'})
    truth = Truth()
    truth.publish(executor, node, feeder, 160)
    assert node.aligned
    for ahead, frame in ((0, ''), (3, ''), (0, 'base_link')):
        s = feeder.model.sample()
        feeder.publish(s.t + ahead * feeder.model.h, gimbal=(s.gimbal_angle[0] + DEG, s.gimbal_rate[0]),
                       clock=False, topics=('platform/gimbal',), gimbal_frame=frame)
        truth.publish(executor, node, feeder, 10)
    # the first sample (no estimate), the last (held), the forged stamps' two
    settle(executor, feeder, 160 + 30 - 2 - 2)
    # the forged and the real message, and any of the stamp's partners taken after both
    assert node.rejected['conflict'] >= 2 and node.rejected['frame'] == 1, dict(node.rejected)
    assert node.gate.unmatched == 2
    assert misleading(feeder, truth) == []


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


def replay_offline(zero: float, at: int, n: int):
    """The rig's run without ROS (core InputGate + estimator, the turn commanded when the
    schedule wants it, as the node does): gimbal angle ``zero`` at sample ``at``.  Returns
    the heading after every sample, the estimator's restarts and events."""
    from gyrocompass_ros.core.estimators import make_estimator
    from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
    from gyrocompass_ros.core.platform import PlatformModel
    from gyrocompass_ros.core.readings import InputGate

    model = PlatformModel(PlatformParams())
    params = AlignmentParams(method='kalman_two_position')
    est, gate = make_estimator(params), InputGate(params)
    headings, events = [], []
    for k in range(n):
        s = model.sample()
        angle = zero if k == at else float(s.gimbal_angle[0])
        stamp = round(s.t * 1e9)
        gate.offer('tilt', stamp, 'platform', tuple(s.tilt[0]))
        gate.offer('velocity', stamp, 'platform', tuple(s.velocity[0]))
        for r in gate.offer('gimbal', stamp, 'platform', (angle, float(s.gimbal_rate[0]))).samples:
            r.feed(est)
            if est.wants_index():
                model.command_index()
            events += est.events
            est.events.clear()
            headings.append(float(est.heading(r.gimbal_angle)[0]))
        model.step()
    return np.array(headings), est.restarts, events


def test_negative_zero_gimbal_reading_is_zero(rig, executor):
    """Issue 18 item 4: a gimbal reading of -0.0 restarts the filter twice "where 0 would be
    fine".  It is not the sign: -0.0 and 0.0 give bit-identical runs (offline), as does any
    reading near 0 while the platform rests at 180 deg: the gimbal shows another position
    than the one followed, so the alignment restarts (a turn unseen, by design), and again
    at the next true reading.  Through the node -- -0.0 survives DDS as -0.0 -- the same."""
    at, n = 140, 150                                      # 70 s: in position 2 (turn 40-58 s)
    plus, minus = replay_offline(0.0, at, n), replay_offline(-0.0, at, n)
    assert np.array_equal(plus[0], minus[0], equal_nan=True) and plus[1:] == minus[1:]
    near = replay_offline(1e-9, at, n)
    assert near[1] == plus[1] == 2 and all('turned unseen' in e for e in plus[2])

    node, feeder = rig({'method': 'kalman_two_position'})
    seen = []
    node.create_subscription(JointState, 'platform/gimbal',
                             lambda m: seen.append(m.position[0]), 5000)
    truth = Truth()
    for k in range(n):                    # each sample taken before the next
        s = feeder.model.sample()
        truth[round(s.t * 1e9)] = float(s.vehicle_heading[0])
        feeder.publish_model(**({'gimbal': (-0.0, s.gimbal_rate[0])} if k == at else {}))
        assert taken(executor, node, feeder), f'sample {k} not taken'
    assert spin_until(executor, lambda: len(seen) == n, 10.0)
    assert math.copysign(1.0, seen[at]) == -1.0 and seen[at] == 0.0
    assert node.estimator.restarts == 2 and node.restarts == 2
    assert 'turned unseen' in node.last_restart
    assert misleading(feeder, truth) == []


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
    truth.publish(executor, node, feeder, 1)                    # which uses the sample at 500 s
    stamp = round(last.t * 1e9)
    assert spin_until(executor, lambda: feeder.headings and feeder.headings[-1].header.stamp.sec * 10 ** 9
                      + feeder.headings[-1].header.stamp.nanosec == stamp, 20.0), 'last heading not published'
    assert misleading(feeder, truth) == []
    assert node.aligned
    assert abs(math.degrees(wrap_pi(node.heading - last.vehicle_heading[0]))) < 0.3
