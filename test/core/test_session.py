"""The alignment without ROS (core.session.AlignmentSession): what the node and the integrity
matrix both drive -- the input gate's reasons, the turn commanded once through its
``Turns``, the published sigma before and after aligned, replies from before a restart,
stale topics by wall time."""
import math

import numpy as np

from gyrocompass_ros.core.params import AlignmentNodeParams, AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.readings import GIMBAL, TILT, VELOCITY
from gyrocompass_ros.core.session import AlignmentSession

OPTIONS = AlignmentNodeParams()


class Turns:
    """Turns the model when asked; the replies are the test's to give."""

    def __init__(self, model=None, ready=True):
        self.model, self.is_ready, self.calls = model, ready, []

    def ready(self):
        return self.is_ready

    def send(self):
        if self.model is not None:
            self.model.command_index()
        self.calls.append(object())
        return self.calls[-1]

    def abandon(self, call):
        pass


def offer_sample(session, s):
    stamp = round(s.t * 1e9)
    session.offer(TILT, stamp, 'platform', s.tilt[0])
    session.offer(VELOCITY, stamp, 'platform', s.velocity[0])
    return session.offer(GIMBAL, stamp, 'platform', (s.gimbal_angle[0], s.gimbal_rate[0]))


def test_a_malformed_gimbal_message_is_the_gates_rejection_counted_logged_and_degrading():
    session = AlignmentSession(AlignmentParams(), OPTIONS)
    model = PlatformModel(PlatformParams())
    assert offer_sample(session, model.sample()) is None           # held until the next sample
    model.step()
    assert offer_sample(session, model.sample()) is not None
    model.step()
    session.take_logs()
    assert session.offer(GIMBAL, round(model.sample().t * 1e9), 'platform', None) is None
    assert session.rejected['malformed'] == 1 and session.rejected_samples == 1
    assert session.received['platform/gimbal'] == 3
    (line,) = session.take_logs()
    assert line.level == 'warning'
    assert line.message == ("platform/gimbal: message rejected (malformed: no angle and rate of joint "
                            "'azimuth'); 1 malformed so far")
    assert session.degraded


def test_the_turn_is_commanded_once_and_the_heading_published_unaligned_until_aligned():
    p = AlignmentParams(method='kalman_two_position')
    model = PlatformModel(PlatformParams())
    turns = Turns(model)
    session = AlignmentSession(p, OPTIONS, turns=turns)
    sigmas, aligned = [], []
    for _ in range(162):                                   # 80 s: the turn at 40 s, aligned ~60 s
        estimate = offer_sample(session, model.sample())
        if turns.calls and session.index.call is turns.calls[-1]:
            session.on_index_reply(turns.calls[-1], session.generation, True, 'turning')
        model.step()
        if estimate is None:                               # the first sample is held
            continue
        sigmas.append(float(estimate.sigma[0]))
        aligned.append(session.aligned)
    assert len(turns.calls) == 1 and session.index.status == 'commanded: turning'
    assert session.result == 'aligned' and session.estimator.turns == 1
    first = aligned.index(True)
    assert all(s >= math.pi for s in sigmas[:first])      # unaligned_sigma_deg = 180 until aligned
    assert sigmas[first] < math.radians(p.aligned_sigma_deg)
    logs = [line.message for line in session.take_logs()]
    assert any(m.startswith('commanding the 180 deg turn at t = 40.0 s') for m in logs)
    assert any(m.startswith('aligned at t = ') for m in logs)
    assert session.take_report() and not session.take_report()       # phase changes, reported once


def test_a_reply_from_before_a_restart_is_ignored_and_the_turn_wanted_again():
    model = PlatformModel(PlatformParams())
    turns = Turns()                                        # the platform never turns
    session = AlignmentSession(AlignmentParams(method='kalman_two_position'), OPTIONS, turns=turns)
    for _ in range(82):
        offer_sample(session, model.sample())
        model.step()
    (call,) = turns.calls
    generation = session.generation
    session.restart('the test restarts it')
    assert session.samples == 0 and session.generation == generation + 1
    assert not session.is_current_call(call, generation)
    session.on_index_reply(call, generation, True, 'turning')
    assert session.index.status == 'not requested'         # the old reply changed nothing
    assert session.take_report()


def test_an_unavailable_service_is_retried_after_index_retry_s_of_sample_time():
    model = PlatformModel(PlatformParams())
    turns = Turns(ready=False)
    session = AlignmentSession(AlignmentParams(method='kalman_two_position'), OPTIONS, turns=turns)
    for _ in range(82):                                    # to 40 s: the turn is wanted
        offer_sample(session, model.sample())
        model.step()
    assert session.index.wanted and session.index.attempts == 1 and not turns.calls
    assert session.index.status == 'platform/index not available (attempt 1)'
    for _ in range(int(OPTIONS.index_retry_s / model.h)):
        offer_sample(session, model.sample())
        model.step()
    assert session.index.attempts == 2


def test_a_topic_without_messages_for_the_wall_timeout_is_stale_then_back():
    wall = [0.0]
    session = AlignmentSession(AlignmentParams(), OPTIONS, wall=lambda: wall[0])
    model = PlatformModel(PlatformParams())
    offer_sample(session, model.sample())
    model.step()
    offer_sample(session, model.sample())
    assert [line.message for line in session.take_logs()] == ['phase waiting -> position1 at t = 0.0 s']
    wall[0] = OPTIONS.stale_wall_timeout_s + 0.1
    assert session.check_stale() and session.stale == {'platform/tilt', 'platform/integrator_velocity',
                                                       'platform/gimbal'}
    assert [line.level for line in session.take_logs()] == ['error'] * 3     # not aligned: an error
    model.step()
    offer_sample(session, model.sample())
    assert session.check_stale() and session.stale == set()
    assert [line.message for line in session.take_logs()][-1] == 'platform/tilt is back'


def test_a_held_sample_is_used_when_the_streams_go_quiet():
    """A complete sample waits for the next (a forged twin of it would drop it), or for
    hold_wall_s of wall time without a message: a stream's end loses no sample."""
    wall = [0.0]
    session = AlignmentSession(AlignmentParams(), OPTIONS, wall=lambda: wall[0])
    model = PlatformModel(PlatformParams())
    offer_sample(session, model.sample())
    model.step()
    assert offer_sample(session, model.sample()).stamp_ns == 0
    wall[0] = 0.9 * OPTIONS.hold_wall_s
    assert session.release_quiet() is None and session.samples == 1
    wall[0] = OPTIONS.hold_wall_s
    assert session.release_quiet().stamp_ns == round(model.h * 1e9) and session.samples == 2
    assert session.release_quiet() is None


def test_a_batch_session_tracks_each_run_aligned_on_its_own_sigma():
    runs = [PlatformParams(vehicle_heading_deg=h) for h in (10.0, 200.0)]
    model = PlatformModel(runs)
    session = AlignmentSession(AlignmentParams(method='kalman_two_position'), OPTIONS, batch=2,
                               turns=Turns(model))
    for _ in range(161):
        s = model.sample()
        stamp = round(s.t * 1e9)
        session.offer(TILT, stamp, 'platform', s.tilt)
        session.offer(VELOCITY, stamp, 'platform', s.velocity)
        estimate = session.offer(GIMBAL, stamp, 'platform', np.stack([s.gimbal_angle, s.gimbal_rate], axis=1))
        if session.index.call is not None:
            session.on_index_reply(session.index.call, session.generation, True, 'turning')
        model.step()
    assert estimate.heading.shape == (2,) and session.aligned_runs.all()
    assert np.array_equal(estimate.sigma, session.estimator.azimuth_sigma)
