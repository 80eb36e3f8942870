"""The turn-commanding state machine (core/index_command.py), without ROS."""
import pytest

from gyrocompass_ros.core.index_command import IndexCommand


def make(attempts=3, retry_s=5.0, reply_timeout_s=2.0):
    return IndexCommand(attempts, retry_s, reply_timeout_s)


def send(ix, now, stamp=None, clock_s=0.0, wall_s=0.0, started=None):
    """Ask ``due`` and, if it says so, send a call (an object) at ``now``; return the call."""
    step = ix.due(now, started, clock_s, wall_s)
    if not step.send:
        return None
    call = object()
    ix.on_sent(call, now if stamp is None else stamp, now, clock_s, wall_s)
    return call


def test_nothing_is_requested_before_the_schedule_wants_a_turn():
    ix = make()
    assert not ix.wanted and ix.status == 'not requested' and not ix.given_up
    assert ix.late_s(None, 100.0) == 0.0


def test_a_wanted_turn_is_called_once_and_commanded_by_the_reply():
    ix = make()
    ix.want(40.0)
    assert ix.status == 'wanted' and ix.wanted_at == ix.first_wanted_at == 40.0
    step = ix.due(40.0, None, 40.0, 0.0)
    assert step.send and ix.attempts == 1
    logs = ix.on_sent('call-1', 40.0, 40.0, 40.0, 0.0)
    assert ix.status == 'requested at 40.0 s'
    assert [(g.level, g.message) for g in logs] == [
        ('info', 'commanding the 180 deg turn at t = 40.0 s (elapsed 40.0 s, attempt 1)')]
    assert not ix.due(40.5, None, 40.5, 0.1).send              # a call is out
    logs = ix.on_reply('call-1', True, 'turning', 40.5)
    assert not ix.wanted and ix.status == 'commanded: turning' and ix.call is None
    assert [(g.level, g.message) for g in logs] == [('info', 'platform/index: turning')]


def test_a_refused_call_is_retried_after_retry_s_of_sample_time_then_given_up():
    ix = make(attempts=2, retry_s=1.0)
    ix.want(2.0)
    first = send(ix, 2.0)
    logs = ix.on_reply(first, False, 'still turning', 2.0)
    assert ix.status == 'refused: still turning' and ix.retry_at == 3.0
    assert logs[0].level == 'warning'
    assert logs[0].message == 'platform/index refused: still turning; trying again in 1 s'
    assert send(ix, 2.5) is None                               # not yet due
    second = send(ix, 3.0)
    assert second is not None and ix.attempts == 2
    logs = ix.on_reply(second, False, None, 3.0)               # failed without a reply
    assert ix.given_up and not ix.wanted
    assert ix.status == 'given up after 2 attempts, last refused: no reply'
    assert [(g.level, g.message) for g in logs] == [
        ('error', 'platform/index given up after 2 attempts, last refused: no reply; '
                  'the alignment cannot turn')]
    assert not ix.due(100.0, None, 100.0, 100.0).send
    assert ix.late_s(None, 100.0) == 0.0                      # no deadline shift once given up


def test_the_service_not_there_counts_as_an_attempt():
    ix = make(attempts=3, retry_s=5.0)
    ix.want(40.0)
    assert ix.due(40.0, None, 40.0, 0.0).send
    logs = ix.on_unavailable(40.0)
    assert ix.status == 'platform/index not available (attempt 1)' and ix.retry_at == 45.0
    assert logs[0].message == 'platform/index platform/index not available (attempt 1); trying again in 5 s'
    assert not ix.due(44.0, None, 44.0, 4.0).send
    assert ix.due(45.0, None, 45.0, 5.0).send and ix.attempts == 2


def test_a_lost_reply_needs_both_clocks_past_the_deadline_and_is_retried_at_once():
    ix = make(attempts=3, retry_s=100.0, reply_timeout_s=2.0)
    ix.want(40.0)
    first = send(ix, 40.0, clock_s=40.0, wall_s=0.0)
    assert ix.reply_deadline == 42.0 and ix.reply_deadline_wall == 2.0
    assert ix.due(60.0, None, 40.0, 0.0) == ix.due(60.0, None, 40.0, 0.0)   # a burst of late samples
    assert not ix.due(60.0, None, 40.0, 0.0).send and ix.call is first
    step = ix.due(60.0, None, 42.0, 0.01)                     # 2 s of /clock, 10 ms of wall
    assert not step.send and step.abandon is None and ix.call is first
    step = ix.due(60.0, None, 42.0, 2.0)                      # lost: tried again at once
    assert step.abandon is first and step.send and ix.attempts == 2 and not ix.given_up
    assert step.logs[0].message == 'platform/index no reply within 2 s (attempt 1); trying again in 0 s'
    second = object()
    ix.on_sent(second, 60.0, 60.0, 42.0, 2.0)
    assert ix.on_reply(first, False, 'late', 60.0) == []      # the abandoned one is ignored
    assert ix.call is second
    ix.on_reply(second, True, 'turning', 60.0)
    assert not ix.wanted and ix.status == 'commanded: turning'


def test_the_last_lost_reply_gives_up():
    ix = make(attempts=1, reply_timeout_s=2.0)
    ix.want(40.0)
    first = send(ix, 40.0, clock_s=40.0, wall_s=0.0)
    step = ix.due(41.0, None, 50.0, 50.0)
    assert step.abandon is first and not step.send and ix.given_up
    assert ix.status == 'given up after 1 attempts, last no reply within 2 s (attempt 1)'
    assert step.logs[0].level == 'error'


def test_a_turn_seen_after_the_request_counts_as_commanded():
    ix = make()
    ix.want(40.0)
    first = send(ix, 40.0)
    step = ix.due(41.0, 40.5, 41.0, 1.0)                      # the reply was lost, the turn runs
    assert step.abandon is first and not step.send and not ix.wanted and ix.call is None
    assert ix.status == 'commanded: turn seen from 40.5 s (reply not received)'
    assert step.logs[0].message == 'platform/index: commanded: turn seen from 40.5 s (reply not received)'


def test_a_turn_from_before_the_request_is_not_this_one():
    ix = make()
    ix.want(40.0)
    send(ix, 40.0)
    step = ix.due(41.0, 20.0, 41.0, 1.0)                      # an earlier turn
    assert not step.send and step.abandon is None and ix.wanted


def test_a_turn_seen_after_giving_up_counts_as_commanded():
    ix = make(attempts=1)
    ix.want(40.0)
    call = send(ix, 40.0)
    ix.on_reply(call, False, 'busy', 40.0)
    assert ix.given_up
    assert ix.seen_after_giving_up(None) == [] and ix.given_up
    logs = ix.seen_after_giving_up(45.0)
    assert not ix.given_up and not ix.wanted
    assert ix.status == 'commanded: turn seen from 45.0 s (after the calls were given up)'
    assert logs[0].message == f'platform/index: {ix.status}'


def test_several_turns_in_a_row_are_each_wanted_once():
    """A multi-position schedule wants a turn, then later another: each gets its own
    attempts; the first one's lateness sets the deadline shift."""
    ix = make(attempts=2)
    ix.want(40.0)
    first = send(ix, 40.5)
    assert ix.late_s(None, 41.0) == pytest.approx(1.0)
    ix.on_reply(first, True, 'turning', 41.0)
    assert ix.late_s(41.5, 60.0) == pytest.approx(1.5)
    ix.want(220.0)
    assert ix.wanted and ix.attempts == 0 and ix.wanted_at == 220.0 and ix.first_wanted_at == 40.0
    assert ix.due(221.0, 41.5, 221.0, 0.0).send               # the first turn is not this one
    ix.on_sent('call-2', 221.0, 221.0, 221.0, 0.0)
    step = ix.due(222.0, 221.5, 222.0, 0.5)                   # the second turn runs
    assert step.abandon == 'call-2' and not ix.wanted
    assert ix.late_s(41.5, 300.0) == pytest.approx(1.5)


def test_a_reset_forgets_the_turns_and_ignores_a_reply_in_flight():
    ix = make()
    ix.want(40.0)
    call = send(ix, 40.0)
    ix.reset()
    assert (ix.wanted, ix.attempts, ix.call, ix.retry_at, ix.wanted_at, ix.first_wanted_at,
            ix.given_up, ix.status) == (False, 0, None, None, None, None, False, 'not requested')
    assert ix.on_reply(call, True, 'turning', 41.0) == []
    assert ix.status == 'not requested'


def test_configure_applies_to_the_turn_being_commanded():
    ix = make(attempts=1)
    ix.want(40.0)
    call = send(ix, 40.0)
    ix.configure(3, 1.0, 2.0)
    ix.on_reply(call, False, 'busy', 40.0)
    assert not ix.given_up and ix.retry_at == 41.0
