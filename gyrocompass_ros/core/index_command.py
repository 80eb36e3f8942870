"""Commanding the 180 deg turn: when to call ``platform/index``, and what came of it.

:class:`IndexCommand` is the state of the alignment node's turn commanding, without ROS:
the node asks :meth:`IndexCommand.due` at every sample whether to call the service,
tells it what it did (:meth:`~IndexCommand.on_sent`, :meth:`~IndexCommand.on_unavailable`)
and what came back (:meth:`~IndexCommand.on_reply`), and logs the lines each step
returns.  The rules:

- the estimator's schedule *wants* a turn (:meth:`~IndexCommand.want`; a multi-position
  schedule wants several, each once); each wanted turn gets up to ``attempts`` calls;
- a refused or unreachable call is tried again ``retry_s`` of sample time later;
- a call without a reply ``reply_timeout_s`` after it was sent, on the node clock
  (``/clock``) *and* on the wall clock, counts as lost (:meth:`~IndexCommand.on_lost`)
  and is tried again at once: over a lossy link sample time runs through many
  deadlines in a burst of late samples, and at 200x real time 2 s of ``/clock`` are
  10 ms of wall time, less than a reply takes;
- a turn the gimbal shows starting after the request counts as commanded even if its
  reply was lost (a retry would only be refused as "still turning"), and so does one
  seen after the calls were given up;
- after the last attempt the turn is *given up* (an error line, and the node reports it).

Times: ``now`` is the estimator's elapsed (sample) time [s]; ``clock_s`` and ``wall_s``
are the node clock and the wall clock [s]; ``started`` is when the latest turn began
(``estimator.last_turn_seen_s``), None before any.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Log:
    """A line for the node's log: ``level`` is ``info``, ``warning`` or ``error``."""
    level: str
    message: str


@dataclass(frozen=True)
class Step:
    """What :meth:`IndexCommand.due` asks the node to do now.

    Attributes
    ----------
    abandon : object or None
        A call to give up on (its reply, if any, is to be ignored and the request
        dropped), or None.
    send : bool
        Call ``platform/index`` now: then :meth:`IndexCommand.on_sent` or, if the
        service is not there, :meth:`IndexCommand.on_unavailable`.
    logs : list of Log
        Lines to log.
    """
    abandon: Any = None
    send: bool = False
    logs: tuple[Log, ...] = ()


class IndexCommand:
    """The turn-commanding state machine of the alignment node (no ROS).

    Parameters
    ----------
    attempts : int
        Calls per wanted turn before it is given up (``index_attempts``).
    retry_s : float
        Sample time after a refused or unreachable call before the next (``index_retry_s``).
    reply_timeout_s : float
        Node-clock and wall time after which a call without reply counts as lost
        (``index_reply_timeout_s``).

    Attributes
    ----------
    wanted : bool
        A turn is wanted and not yet commanded or given up.
    attempts : int
        Calls made for the wanted turn.
    call : object or None
        The call in flight (the node's future), None if none.
    retry_at : float or None
        Sample time before which no call is made.
    reply_deadline, reply_deadline_wall : float or None
        Node-clock and wall time after which the call in flight counts as lost.
    wanted_at, first_wanted_at : float or None
        Sample time the latest turn / the first turn was wanted.
    given_up : bool
        The calls for the wanted turn were given up and no turn was seen since.
    status : str
        The ``index`` diagnostic value.
    """

    def __init__(self, attempts: int, retry_s: float, reply_timeout_s: float):
        self.configure(attempts, retry_s, reply_timeout_s)
        self.reply_deadline: float | None = None
        self.reply_deadline_wall: float | None = None
        self.reset()

    def configure(self, attempts: int, retry_s: float, reply_timeout_s: float) -> None:
        """Set the limits (node options apply at once, also to a turn being commanded)."""
        self.max_attempts, self.retry_s, self.reply_timeout_s = attempts, retry_s, reply_timeout_s

    def reset(self) -> None:
        """Forget every turn (the alignment restarted); a call in flight is ignored."""
        self.wanted = False
        self.attempts = 0
        self.call = None
        self.retry_at: float | None = None
        self.wanted_at: float | None = None
        self.first_wanted_at: float | None = None
        self.given_up = False
        self.status = 'not requested'

    # ------------------------------------------------------------------ the schedule
    def want(self, now: float) -> None:
        """The estimator's schedule wants a turn at sample time ``now``."""
        self.wanted = True
        self.attempts = 0
        self.retry_at = None
        self.status = 'wanted'
        self.wanted_at = now
        if self.first_wanted_at is None:
            self.first_wanted_at = now

    def late_s(self, first_started: float | None, now: float) -> float:
        """How much later than wanted the first turn started (or, not yet started, how
        late it is now) [s]; 0 before any turn was wanted and once the calls were given up."""
        if self.first_wanted_at is None or self.given_up:
            return 0.0
        late = (first_started if first_started is not None else now) - self.first_wanted_at
        return max(late, 0.0)

    def _seen(self, started: float | None) -> bool:
        return started is not None and self.wanted_at is not None and started >= self.wanted_at

    def seen_after_giving_up(self, started: float | None) -> list[Log]:
        """A turn that started after the request although its calls were given up: commanded."""
        if not (self.given_up and self._seen(started)):
            return []
        self.given_up = False
        self.wanted = False
        self.call = None
        self.status = f'commanded: turn seen from {started:.1f} s (after the calls were given up)'
        return [Log('info', f'platform/index: {self.status}')]

    # ------------------------------------------------------------------ the calls
    def due(self, now: float, started: float | None, clock_s: float, wall_s: float) -> Step:
        """What to do at sample time ``now`` while a turn is wanted (see :class:`Step`)."""
        if self.attempts and self._seen(started):
            abandon, self.call = self.call, None
            self.wanted = False
            self.status = f'commanded: turn seen from {started:.1f} s (reply not received)'
            return Step(abandon=abandon, logs=(Log('info', f'platform/index: {self.status}'),))
        abandon = None
        logs: list[Log] = []
        if self.call is not None:
            if clock_s < self.reply_deadline or wall_s < self.reply_deadline_wall:
                return Step()
            abandon = self.call
            logs = self.on_lost(now)
        if self.retry_at is not None and now < self.retry_at:
            return Step(abandon=abandon, logs=tuple(logs))
        if self.attempts >= self.max_attempts or not self.wanted:
            return Step(abandon=abandon, logs=tuple(logs))
        self.attempts += 1
        return Step(abandon=abandon, send=True, logs=tuple(logs))

    def on_lost(self, now: float) -> list[Log]:
        """The call in flight got no reply by its deadline: a failed attempt, retried at once."""
        self.call = None
        self.retry_at = now
        return self._failed(f'no reply within {self.reply_timeout_s:g} s (attempt {self.attempts})',
                            retry_in=0.0)

    def on_unavailable(self, now: float) -> list[Log]:
        """The service was not there when :meth:`due` said to call it."""
        self.retry_at = now + self.retry_s
        self.status = f'platform/index not available (attempt {self.attempts})'
        return self._failed(self.status)

    def on_sent(self, call: Any, stamp: float, now: float, clock_s: float, wall_s: float) -> list[Log]:
        """The call ``call`` went out at the sample stamped ``stamp`` [s]."""
        self.status = f'requested at {stamp:.1f} s'
        self.reply_deadline = clock_s + self.reply_timeout_s
        self.reply_deadline_wall = wall_s + self.reply_timeout_s
        self.call = call
        return [Log('info', f'commanding the 180 deg turn at t = {stamp:.1f} s '
                            f'(elapsed {now:.1f} s, attempt {self.attempts})')]

    def on_reply(self, call: Any, success: bool, message: str | None, now: float) -> list[Log]:
        """The reply to ``call`` (``message`` None: the call failed without a reply);
        a reply to a call given up as lost, or from before a restart, is ignored."""
        if call is None or call is not self.call:
            return []
        self.call = None
        if success:
            self.wanted = False
            self.status = f'commanded: {message}'
            return [Log('info', f'platform/index: {message}')]
        self.retry_at = now + self.retry_s
        self.status = f'refused: {message if message is not None else "no reply"}'
        return self._failed(self.status)

    def _failed(self, status: str, retry_in: float | None = None) -> list[Log]:
        retry_in = self.retry_s if retry_in is None else retry_in
        if self.attempts >= self.max_attempts:
            self.wanted = False
            self.given_up = True
            self.status = f'given up after {self.attempts} attempts, last {status}'
            return [Log('error', f'platform/index {self.status}; the alignment cannot turn')]
        self.status = status
        return [Log('warning', f'platform/index {status}; trying again in {retry_in:g} s')]
