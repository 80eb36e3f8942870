"""One alignment, without ROS: what the ``alignment`` node does between its subscriptions
and its publishers.

:class:`AlignmentSession` holds the :class:`~gyrocompass_ros.core.readings.InputGate`, the
estimator (:func:`~gyrocompass_ros.core.estimators.make_estimator`), the turn commanding
(:class:`~gyrocompass_ros.core.index_command.IndexCommand`), the counters and the stale and
degraded tracking.  Its caller hands it sensor messages (:meth:`AlignmentSession.offer`),
restarts it, asks it for the status (:meth:`~AlignmentSession.snapshot`) and publishes
what it returns; the session never logs or publishes itself: it queues
:class:`~gyrocompass_ros.core.index_command.Log` lines (:meth:`~AlignmentSession.take_logs`)
and says when the status is to be reported at once (:meth:`~AlignmentSession.take_report`).

Two callers drive it: the alignment node (``nodes/alignment.py``: a batch of one, the
platform's turn through the ``platform/index`` service) and the integrity stress matrix
(``analysis/integrity/integrity.run_case``: a batch of runs over the platform model, the model
turned directly), so the matrix exercises the node's own path.  The turn is commanded
through a :class:`Turns` the caller gives; the clocks are callables the caller gives
(node clock and wall clock [s]).

The estimator is read through its public attributes only; what the common interface does
not have yet (the Kalman filter's innovation rejections and consistency, a per-run aligned
flag) is read in one place, :meth:`AlignmentSession._estimator_rejected`,
:meth:`~AlignmentSession._estimator_inconsistent` and :attr:`~AlignmentSession.aligned_runs`.
"""
from __future__ import annotations

import math
from collections import Counter
from typing import Any, Callable, NamedTuple, Protocol

import numpy as np

from ..contract import GIMBAL_TOPIC, SENSOR_TOPICS, TILT_TOPIC, VELOCITY_TOPIC
from .alignment_status import AlignmentSnapshot
from .angles import heading_deg
from .estimators import UNALIGNED_SIGMA, Estimator, make_estimator
from .index_command import IndexCommand, Log
from .params import AlignmentNodeParams, AlignmentParams
from .readings import GIMBAL, TILT, VELOCITY, InputGate, Plausibility, Readings
from .units import DEG

DEGRADED_HOLD_S = 30.0     # stamp time a gap or rejection keeps the status at WARN
TOPIC = {TILT: TILT_TOPIC, VELOCITY: VELOCITY_TOPIC, GIMBAL: GIMBAL_TOPIC}   # role -> topic
ROLE = {topic: role for role, topic in TOPIC.items()}
_NO_REJECTIONS: Counter = Counter()      # an estimator without a measurement gate


class Turns(Protocol):
    """What commands the platform's 180 deg turn (the node: its ``platform/index`` client)."""

    def ready(self) -> bool:
        """The turn can be asked for now (the service is there)."""

    def send(self) -> Any:
        """Ask for a turn; a handle of the call, whose reply comes to
        :meth:`AlignmentSession.on_index_reply`."""

    def abandon(self, call: Any) -> None:
        """Forget the call ``call`` (given up as lost)."""


class Estimate(NamedTuple):
    """What a consumer is given of the current estimate, per run (arrays ``(B,)``, ``(B, 2)``).

    ``exists``: the heading is a number and its sigma below the estimators' "no estimate"
    value (the Kalman filters' first sample has u = 0): only then is it published.
    ``sigma`` is the published one: at least ``unaligned_sigma_deg`` until aligned.
    """
    heading: np.ndarray
    sigma: np.ndarray
    exists: np.ndarray
    drift: np.ndarray
    stamp_ns: int = 0           # the sample's stamp, exactly as received (0: not a sample's)


class AlignmentSession:
    """The alignment's state and rules, without ROS, for ``batch`` runs at once.

    Parameters
    ----------
    params : AlignmentParams
    options : AlignmentNodeParams
    batch : int
        Runs (the node: 1).
    method : str or None
        The estimator (default ``params.method``).
    clock, wall : callable returning float
        The node clock (``/clock`` on sim time) and the wall clock [s].
    future_check : bool
        Stamps too far ahead of the clock (``offer(..., now_ns=...)``) are rejected
        (the node on sim time).
    turns : Turns or None
        What commands the turn; None: nothing can (a wanted turn stays wanted).

    Attributes
    ----------
    estimator, gate, index
        The estimator, the input gate and the turn commanding.
    received : collections.Counter
        Messages offered per sensor topic, since the start.
    samples, restarts : int
        Samples fed since the last restart; restarts since the start.
    last_restart : str
        The estimator's last restart and its reason.
    heading : ndarray (B,)
        Last published heading per run [rad] (nan before any).
    last_stamp_s : float
        Stamp of the last sample fed [s] (nan before any).
    stale : set of str
        The sensor topics now stale (:meth:`check_stale`).
    generation : int
        Counts restarts of every kind: a reply to a call made before is ignored.
    """

    def __init__(self, params: AlignmentParams, options: AlignmentNodeParams, batch: int = 1,
                 method: str | None = None, clock: Callable[[], float] = lambda: 0.0,
                 wall: Callable[[], float] = lambda: 0.0, future_check: bool = False,
                 turns: Turns | None = None):
        self.params, self.options = params, options
        self.batch, self.method = batch, method
        self.clock, self.wall, self.turns = clock, wall, turns
        self.estimator: Estimator = make_estimator(params, batch, method)
        self.received: Counter[str] = Counter()
        self.gate = InputGate(params, frame_id=options.sensor_frame_id,
                              max_future_s=options.max_future_s if future_check else None)
        self.restarts = 0
        self.last_restart = ''
        self.generation = 0
        self._degraded_at = -math.inf          # stamp of the last gap or rejection [s]
        self._gaps_seen = 0
        self._alive_wall = dict.fromkeys(SENSOR_TOPICS, self.wall())
        self._message_wall = self.wall()
        self.stale: set[str] = set()
        self.index = IndexCommand(options.index_attempts, options.index_retry_s,
                                  options.index_reply_timeout_s)
        self._logs: list[Log] = []
        self._report = False
        self._clear()

    # ------------------------------------------------------------------ what the caller takes
    def take_logs(self) -> list[Log]:
        """The log lines queued since the last call, oldest first."""
        logs, self._logs = self._logs, []
        return logs

    def take_report(self) -> bool:
        """True once after something the status is to be reported for at once (a phase or
        result change, a restart, a turn given up)."""
        report, self._report = self._report, False
        return report

    def _say(self, level: str, message: str) -> None:
        self._logs.append(Log(level, message))

    # ------------------------------------------------------------------ state
    def _clear(self) -> None:
        """Forget everything of the current alignment (not the counters)."""
        self.gate.reset()
        self.samples = 0
        self.heading = np.full(self.batch, math.nan)
        self.last_stamp_s = math.nan
        self.index.reset()
        self.generation += 1
        self._aligned_once = np.zeros(self.batch, bool)

    @property
    def phase(self) -> str:
        """``waiting`` before the first sample, then the estimator's phase."""
        return 'waiting' if self.samples == 0 else self.estimator.phase

    @property
    def aligned(self) -> bool:
        return self.estimator.time_aligned is not None

    @property
    def result(self) -> str:
        """``aligned``, ``failed`` (not aligned within ``duration_s``) or ``aligning``."""
        if self.aligned:
            return 'aligned'
        if self.samples and self.estimator.elapsed >= self.deadline_s:
            return 'failed'
        return 'aligning'

    @property
    def deadline_s(self) -> float:
        """Elapsed time by which the alignment must be aligned: ``duration_s``, later by as
        much as the turn started after the schedule wanted it (the service call's latency;
        the double schedule counts position 2 from the end of the turn)."""
        # the first turn's start (first_turn_seen_s), not the latest's
        return self.params.duration_s + self.index.late_s(self.estimator.first_turn_seen_s,
                                                          self.estimator.elapsed)

    @property
    def rejected(self) -> Counter:
        """Messages and measurements not used since the start, by reason: the input
        gate's (``core.readings``) and the filter's innovation gate (``innovation``)."""
        out = Counter(self.gate.rejected)
        out.update(self._estimator_rejected())
        return +out                         # only the reasons that happened

    @property
    def rejected_samples(self) -> int:
        """Sensor messages rejected since the start (all reasons)."""
        return sum(self.gate.rejected.values())

    @property
    def unmatched(self) -> int:
        return self.gate.unmatched

    @property
    def pending(self) -> int:
        """Incomplete samples waiting for their partner messages."""
        return self.gate.pending

    @property
    def inconsistent(self) -> bool:
        """The filter's innovations fail their chi-square test (sigma inflated meanwhile)."""
        return bool(np.any(self._estimator_inconsistent()))

    @property
    def degraded(self) -> bool:
        """A gap or a rejected input within the last DEGRADED_HOLD_S of stamps."""
        return self.last_stamp_s - self._degraded_at <= DEGRADED_HOLD_S

    # ------------------------------------------------------------------ the estimator's part
    # what the estimators' common interface does not say yet, read here and nowhere else
    def _estimator_rejected(self) -> Counter:
        """Measurements the estimator refused, by reason (the Kalman filters' ``rejected``)."""
        rejected: Counter = getattr(self.estimator, 'rejected', _NO_REJECTIONS)
        return rejected

    def _estimator_inconsistent(self):
        """Per run, the estimator's own consistency check fails (the Kalman filters'
        ``inconsistent``; False for the others)."""
        return getattr(self.estimator, 'inconsistent', False)

    @property
    def aligned_runs(self) -> np.ndarray:
        """Per run, the alignment is aligned (its heading is published with its own sigma).

        One run: the estimator says so (``time_aligned``).  An estimator marks its whole
        batch aligned at once, so in a batch each run counts as aligned once its sigma is
        below ``aligned_sigma_deg`` (since the last restart of any of the runs), as one
        node per run would see it until the estimator says it per run."""
        if self.batch == 1:
            return np.array([self.aligned])
        return self._aligned_once

    def _track_aligned(self, restarted: bool) -> None:
        if self.batch == 1:
            return
        below = self.estimator.azimuth_sigma < self.params.aligned_sigma_deg * DEG
        self._aligned_once = below if restarted else self._aligned_once | below

    # ------------------------------------------------------------------ input
    def offer(self, role: str, stamp_ns: int, frame_id: str, values,
              now_ns: int | None = None) -> Estimate | None:
        """One sensor message (``values`` None: one the caller could not read); returns
        the estimate to publish if it released a sample (the gate holds a complete sample
        until every topic has moved past its stamp), else None."""
        topic = TOPIC[role]
        self.received[topic] += 1
        self._message_wall = self.wall()
        offered = self.gate.offer(role, stamp_ns, frame_id, values, now_ns)
        if offered.reason:
            self._rejection(topic, offered.reason, offered.detail)
            return None
        self._alive_wall[topic] = self.wall()
        return self._feed_all(offered.samples)

    def flush(self) -> Estimate | None:
        """Feed the samples the gate still holds (a stream's end, e.g. a bag's); the last
        estimate, if any."""
        return self._feed_all(self.gate.flush())

    def release_quiet(self) -> Estimate | None:
        """Feed the samples the gate holds once no sensor message came for ``hold_wall_s``
        of wall time (a stream's end, a live sensor between samples); the last estimate."""
        if self.gate.held and self.wall() - self._message_wall >= self.options.hold_wall_s:
            return self.flush()
        return None

    def _feed_all(self, samples) -> Estimate | None:
        estimate = None
        for r in samples:
            estimate = self._feed(r)
        return estimate

    def _rejection(self, topic: str, reason: str, detail: str) -> None:
        n = self.gate.rejected[reason]
        self._degraded_at = self.last_stamp_s if math.isfinite(self.last_stamp_s) else self._degraded_at
        if n == 1 or n % 100 == 0:
            self._say('warning', f'{topic}: message rejected ({reason}: {detail}); {n} {reason} so far')

    def _feed(self, r: Readings) -> Estimate:
        """Feed one complete sample to the estimator; the estimate to publish."""
        est = self.estimator
        before = (self.phase, self.result)
        restarts = est.restarts
        gated = self._estimator_rejected()['innovation']
        r.feed(est)
        if self._estimator_rejected()['innovation'] != gated:
            self._degraded_at = r.t
            n = self._estimator_rejected()['innovation']
            if gated == 0 or n // 100 != gated // 100:
                self._say('warning', f'measurement rejected by the innovation gate at t = {r.t:.1f} s '
                                     f'(beyond {self.params.innovation_gate:g} sigma); {n} so far')
        self.samples += 1
        self.last_stamp_s = r.t
        if self.gate.gaps != self._gaps_seen:            # the gate saw a gap before this sample
            self._gaps_seen = self.gate.gaps
            self._degraded_at = r.t
            self._say('warning', f'{self.gate.missing} samples missing so far ({self.gate.gaps} gaps); '
                                 f'the estimator propagates over the gap')
        for event in est.events:
            # a lost estimate is an error; a gap or an inconsistency restarts by design
            self._say('error' if 'not finite' in event else 'warning', f'alignment {event}')
            self.last_restart = event
        est.events.clear()
        restarted = est.restarts != restarts
        if restarted:
            self.restarts += 1
            self.samples = 1 if est.t0 is not None else 0
            self.index.reset()
            self.generation += 1
        self._track_aligned(restarted)
        self._index_logs(self.index.seen_after_giving_up(est.last_turn_seen_s))
        if est.wants_index():
            self.index.want(est.elapsed)
        if self.index.wanted:
            self.command_index()
        estimate = self.estimate(r.gimbal_angle)._replace(stamp_ns=r.stamp_ns)
        self.heading = np.where(estimate.exists, estimate.heading, self.heading)
        if (self.phase, self.result) != before:
            self._phase_change(*before)
        return estimate

    def estimate(self, gimbal_angle) -> Estimate:
        """The estimate as published with the gimbal reading ``gimbal_angle`` (B,)."""
        est = self.estimator
        heading = est.heading(gimbal_angle)
        sigma = est.azimuth_sigma
        exists = np.isfinite(heading) & (sigma < UNALIGNED_SIGMA)
        published = np.where(self.aligned_runs, sigma,
                             np.maximum(sigma, math.radians(self.options.unaligned_sigma_deg)))
        return Estimate(heading, published, exists, est.drift)

    def _phase_change(self, phase: str, result: str) -> None:
        """Log a change of phase or result (from ``phase``, ``result``); report it at once."""
        est = self.estimator
        if self.phase != phase:
            self._say('info', f'phase {phase} -> {self.phase} at t = {self.last_stamp_s:.1f} s')
        if self.result != result and self.result == 'aligned':
            self._say('info', f'aligned at t = {self.last_stamp_s:.1f} s (after {est.time_aligned:.1f} s): '
                              f'heading {heading_deg(float(self.heading[0])):.3f} deg, sigma '
                              f'{math.degrees(est.azimuth_sigma[0]):.3f} deg')
        elif self.result != result and self.result == 'failed':
            self._say('error', f'not aligned within {self.deadline_s:g} s (duration_s): sigma '
                               f'{math.degrees(est.azimuth_sigma[0]):.3g} deg > aligned_sigma_deg = '
                               f'{self.params.aligned_sigma_deg:g}')
        self._report = True

    # ------------------------------------------------------------------ the turn
    def command_index(self) -> None:
        """Ask for the turn unless a call is out or a retry is not yet due.

        The rules are :class:`~gyrocompass_ros.core.index_command.IndexCommand`'s: retries
        are timed by the estimator's elapsed (sample) time, the reply deadline by the node
        clock (``/clock`` on sim time) and the wall clock; a call without a reply
        ``index_reply_timeout_s`` after it was sent is abandoned and retried at once; a turn
        the gimbal shows after the request counts as commanded even if its reply was lost.
        """
        ix, est = self.index, self.estimator
        now = est.elapsed
        step = ix.due(now, est.last_turn_seen_s, self.clock(), self.wall())
        if step.abandon is not None and self.turns is not None:
            self.turns.abandon(step.abandon)
        self._index_logs(step.logs)
        if not step.send:
            return
        if self.turns is None or not self.turns.ready():
            self._index_logs(ix.on_unavailable(now))
            return
        clock_s, wall_s = self.clock(), self.wall()
        call = self.turns.send()
        self._index_logs(ix.on_sent(call, self.last_stamp_s, now, clock_s, wall_s))

    def is_current_call(self, call: Any, generation: int) -> bool:
        """``call``, made in generation ``generation``, is the one in flight (not one from
        before a restart, nor one given up as lost)."""
        return generation == self.generation and call is self.index.call

    def on_index_reply(self, call: Any, generation: int, success: bool, message: str | None) -> None:
        """The reply to ``call``, made in generation ``generation`` (``message`` None: the
        call failed without a reply); one that is not :meth:`is_current_call` is ignored."""
        if not self.is_current_call(call, generation):
            return
        self._index_logs(self.index.on_reply(call, success, message, self.estimator.elapsed))

    def _index_logs(self, logs) -> None:
        """Queue the state machine's lines; a give-up (the error line) is reported at once."""
        self._logs.extend(logs)
        if any(line.level == 'error' for line in logs):
            self._report = True

    # ------------------------------------------------------------------ stale topics
    def stale_topics(self) -> list[str]:
        """Sensor topics without a usable message for ``stale_timeout_s`` of stamp time
        while others arrive, or for ``stale_wall_timeout_s`` of wall time."""
        o = self.options
        wall = self.wall()
        # the newest stamp of any sensor topic, not /clock: /clock is always current
        # while the sensor queues may lag behind it when the node is busy
        ref = max((s for s in self.gate.last_stamp.values() if s is not None), default=None)
        stale = []
        for topic in SENSOR_TOPICS:
            last = self.gate.last_stamp[ROLE[topic]]
            if last is None:
                last = self.gate.first_stamp
            if wall - self._alive_wall[topic] > o.stale_wall_timeout_s or (
                    last is not None and ref is not None and ref - last > o.stale_timeout_s * 1e9):
                stale.append(topic)
        return stale

    def check_stale(self) -> bool:
        """Update the stale set, log changes; True if it changed."""
        stale = set(self.stale_topics())
        if stale == self.stale:
            return False
        for topic in sorted(stale - self.stale):
            why = (f'no usable message for {self.options.stale_timeout_s:g} s (sim) or '
                   f'{self.options.stale_wall_timeout_s:g} s (wall)')
            # a stream that stops after the result (a finite simulation, a bag's end) is
            # not an error: the result stands
            if self.aligned:
                self._say('warning', f'{topic} is stopped: {why}')
            else:
                self._say('error', f'{topic} is stale: {why}')
        for topic in sorted(self.stale - stale):
            self._say('info', f'{topic} is back')
        self.stale = stale
        return True

    # ------------------------------------------------------------------ restart, options
    def restart(self, reason: str, params: AlignmentParams | None = None) -> None:
        """Start the alignment again: reset (or rebuild, if ``params`` differ) the
        estimator, clear the buffers and the schedule; one log line; reported at once."""
        if params is not None and params != self.params:
            self.params = params
            self.estimator = make_estimator(params, self.batch, self.method)
            self.gate.limits = Plausibility.from_params(params)
            self.gate.step_s = params.step_s
        else:
            self.estimator.reset()
        self.restarts += 1
        self._clear()
        self._alive_wall = dict.fromkeys(SENSOR_TOPICS, self.wall())
        self._say('warning', f'alignment restarted ({reason}); waiting for samples')
        self.check_stale()
        self._report = True

    def configure(self, options: AlignmentNodeParams) -> None:
        """New options, applied at once (the turn commanding's limits too)."""
        self.options = options
        self.index.configure(options.index_attempts, options.index_retry_s, options.index_reply_timeout_s)

    # ------------------------------------------------------------------ status
    def snapshot(self) -> AlignmentSnapshot:
        """What the status is made of, now (of the first run)."""
        est = self.estimator
        return AlignmentSnapshot(
            method=self.params.method, kalman_variant=self.params.kalman_variant,
            phase=self.phase, result=self.result, deadline_s=self.deadline_s,
            samples=self.samples, stamp_s=self.last_stamp_s, heading=float(self.heading[0]),
            sigma=est.azimuth_sigma[0], elapsed=est.elapsed, time_aligned=est.time_aligned,
            drift=est.drift[0], drift_sigma=est.drift_sigma[0], rejected=self.rejected,
            rejected_samples=self.rejected_samples, gaps=self.gate.gaps, missing=self.gate.missing,
            inconsistent=self.inconsistent, degraded=self.degraded,
            estimator_restarts=est.restarts, last_restart=self.last_restart,
            unmatched=self.unmatched, stale=sorted(self.stale),
            index_given_up=self.index.given_up, index_status=self.index.status,
            restarts=self.restarts)
