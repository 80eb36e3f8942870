"""ROS 2 node ``alignment``: azimuth alignment (true north) of the platform (DESIGN.md §4).

The node is the ROS adapter of :func:`~gyrocompass_ros.core.estimators.make_estimator`;
it does over topics what :func:`~gyrocompass_ros.core.procedure.run_alignment` does
over the model:

1. subscribe ``platform/tilt``, ``platform/integrator_velocity`` and
   ``platform/gimbal`` (reliable, depth ``qos_depth``, as the simulator publishes);
2. match the three by header stamp (exactly: the simulator stamps one step's readings
   alike) and feed each complete sample to the estimator, in stamp order;
3. call ``platform/index`` (std_srvs/Trigger, asynchronously) whenever the estimator's
   schedule wants a 180 deg turn (``wants_index()``: once, or ``index_count`` times for
   a multi-position Kalman schedule; the rules, retries and deadlines are
   :class:`~gyrocompass_ros.core.index_command.IndexCommand`'s); the estimator follows each turn
   from the gimbal rate, and the vehicle heading is ``platform azimuth - gimbal angle``
   of each sample;
4. publish, stamped with the sample's stamp, at every sample once an estimate exists:
   ``alignment/heading`` (sensor_msgs/Imu), ``alignment/heading_deg``
   (std_msgs/Float64) and ``alignment/gyro_drift`` (geometry_msgs/Vector3Stamped);
   ``/diagnostics`` about once per ``diagnostics_period_s`` of node-clock time, at
   every phase change and restart, and once per wall second while the clock stands
   still.

Run it with ``use_sim_time:=true`` (the launch file, the main job and the tests do):
its timers and the stale-topic test then follow ``/clock``, and a backward jump of
``/clock`` (``sim/reset``, a bag played again or looped) restarts the alignment.

Bad input never reaches the estimator: a message with a NaN/Inf value, an unreadable
gimbal message, a stamp not later than the topic's previous one or than the last fed
sample (out of order), or (on sim time) a stamp more than ``max_future_s`` ahead of
``/clock`` (in flight from before a clock jump) is rejected and counted; a sample
whose partner messages never arrive is dropped (``unmatched_samples``).

Parameters: every field of :class:`~gyrocompass_ros.core.params.AlignmentParams` (set
at runtime they are validated at once and take effect at the next restart; ``method``
and ``kalman_variant`` are read-only) and of :class:`AlignmentNodeParams` (at once).
"""
from __future__ import annotations

import math
import sys
from collections import Counter
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockChange, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from gyrocompass_ros.contract import (ALIGNMENT_STATUS, ALIGNMENT_TOPICS, DIAGNOSTICS_TOPIC,
                                      DRIFT_TOPIC, GIMBAL_JOINT, GIMBAL_TOPIC, HEADING_DEG_TOPIC,
                                      HEADING_TOPIC, INDEX_SERVICE, PLATFORM_FRAME, QOS_DEPTH,
                                      RESTART_SERVICE, SENSOR_TOPICS, TILT_TOPIC, VEHICLE_FRAME,
                                      VELOCITY_TOPIC, joint_values, stamp_ns)
from gyrocompass_ros.core.alignment_status import AlignmentSnapshot, alignment_status
from gyrocompass_ros.core.angles import heading_deg
from gyrocompass_ros.core.estimators import UNALIGNED_SIGMA, make_estimator
from gyrocompass_ros.core.index_command import IndexCommand, Log
from gyrocompass_ros.core.params import AlignmentParams
from gyrocompass_ros.core.readings import GIMBAL as GIMBAL_ROLE
from gyrocompass_ros.core.readings import TILT as TILT_ROLE
from gyrocompass_ros.core.readings import VELOCITY as VELOCITY_ROLE
from gyrocompass_ros.core.readings import InputGate, Plausibility, Readings
from gyrocompass_ros.core.rep103 import heading_to_quaternion
from gyrocompass_ros.core.schema import Schema, param
from gyrocompass_ros.core.warmup import warm_up_estimator
from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos
from gyrocompass_ros.nodes.ros_params import declare_schema, guard_clock, read_schema, run_node

NODE_NAME = 'alignment'
STATUS_NAME = ALIGNMENT_STATUS
TILT, VELOCITY, GIMBAL = TILT_TOPIC, VELOCITY_TOPIC, GIMBAL_TOPIC
OUTPUT_TOPICS = ALIGNMENT_TOPICS
ROLE = {TILT: TILT_ROLE, VELOCITY: VELOCITY_ROLE, GIMBAL: GIMBAL_ROLE}
DEGRADED_HOLD_S = 30.0     # stamp time a gap or rejection keeps the status at WARN
WALL_TICK_S = 1.0          # wall period of the stale check while the clock stands still
MIN_VARIANCE = 1e-12       # rad^2; a covariance entry is never zero


@dataclass(frozen=True)
class AlignmentNodeParams(Schema):
    """Parameters of the alignment node itself (frames, timeouts, reporting)."""
    frame_id: str = param(VEHICLE_FRAME, '', 'frame_id of alignment/heading (the vehicle)',
                          read_only=True)
    qos_depth: int = param(QOS_DEPTH, '1', 'history depth of the sensor subscriptions (as the '
                           'simulator publishes)', min=1, max=1000000, read_only=True)
    stale_timeout_s: float = param(5.0, 's', 'a sensor topic is stale after this much time of its '
                                   'stamps (or of /clock) without a usable message while the others '
                                   'arrive', min=0.0, min_open=True, max=3600.0)
    stale_wall_timeout_s: float = param(5.0, 's', 'a sensor topic is stale after this much wall-clock '
                                        'time without a usable message', min=0.0, min_open=True, max=3600.0)
    max_future_s: float = param(2.0, 's', 'on sim time, a message stamped more than this ahead of '
                                '/clock is rejected (it was in flight when the clock jumped back)',
                                min=0.0, max=3600.0)
    diagnostics_period_s: float = param(1.0, 's', 'period of /diagnostics in node-clock time',
                                        min=0.01, max=3600.0)
    roll_pitch_sigma_deg: float = param(1.0, 'deg', 'sigma given to roll and pitch in '
                                        'alignment/heading (not measured: the vehicle is taken level)',
                                        min=0.0, min_open=True, max=180.0)
    unaligned_sigma_deg: float = param(180.0, 'deg', 'yaw sigma given in alignment/heading until the '
                                       'alignment is aligned', min=0.0, min_open=True, max=1e6)
    index_retry_s: float = param(5.0, 's', 'a refused or unreachable platform/index is tried again '
                                 'after this much (sim) time', min=0.01, max=3600.0)
    index_reply_timeout_s: float = param(2.0, 's', 'a platform/index call without a reply after '
                                         'this much node-clock (/clock) time counts as lost and is '
                                         'tried again at once (a lost reply costs this, not '
                                         'index_retry_s)',
                                         min=0.01, max=3600.0)
    index_attempts: int = param(3, '1', 'platform/index calls before the turn is given up',
                                min=1, max=100)
    sensor_frame_id: str = param(PLATFORM_FRAME, '', 'frame_id the tilt and velocity messages must '
                                 'carry (others are rejected)', read_only=True)


def heading_msg(stamp, frame_id: str, heading_rad: float, yaw_variance: float,
                roll_pitch_variance: float, msg: Imu | None = None) -> Imu:
    """``sensor_msgs/Imu`` of a vehicle heading: REP-103 ENU quaternion (yaw = pi/2 - heading),
    orientation covariance in rad^2 (roll, pitch, yaw), angular velocity and linear
    acceleration marked not provided (covariance[0] = -1).

    ``msg``, a message an earlier call returned, is filled again instead of a new one
    (publishing copies it; the node publishes one per sample)."""
    if msg is None:
        msg = Imu()
        msg.angular_velocity_covariance[0] = -1.0
        msg.linear_acceleration_covariance[0] = -1.0
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    o = msg.orientation
    o.x, o.y, o.z, o.w = heading_to_quaternion(heading_rad).tolist()
    cov = msg.orientation_covariance                # the message's own array: the other six stay 0
    cov[0] = cov[4] = max(float(roll_pitch_variance), MIN_VARIANCE)
    cov[8] = max(float(yaw_variance), MIN_VARIANCE)
    return msg


class AlignmentNode(Node):
    """The azimuth alignment as a ROS 2 node; keyword arguments go to ``Node``.

    Attributes
    ----------
    estimator : gyrocompass_ros.core.estimators.Estimator
        The estimator being fed (rebuilt at a restart if parameters changed).
    received, published : collections.Counter
        Messages received per sensor topic and published per output topic.
    rejected : collections.Counter
        Rejected messages by reason (``nonfinite``, ``malformed``, ``out_of_order``,
        ``future``), since the node started.
    samples, unmatched, restarts : int
        Samples fed (since the last restart), samples dropped for a missing partner
        message, restarts (since the node started).

    Raises
    ------
    ParameterError
        A start-up parameter value is refused; the message names the parameter.
    """

    SCHEMAS = (AlignmentParams, AlignmentNodeParams)
    USAGE = """Azimuth alignment (true north) of the platform by gyrocompassing.  Subscribes
platform/tilt, platform/integrator_velocity, platform/gimbal (run it with
use_sim_time:=true), commands the 180 deg turn through platform/index, and publishes
alignment/heading (sensor_msgs/Imu, REP-103, covariance in rad^2),
alignment/heading_deg, alignment/gyro_drift and /diagnostics; service
alignment/restart.  Estimator parameters set at runtime take effect at the next
restart, node options at once."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.params = declare_schema(self, AlignmentParams)
        self.options = declare_schema(self, AlignmentNodeParams)
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.estimator = make_estimator(self.params)
        # compile the estimator's kernels, or load them from numba's cache, before any
        # subscription exists: a simulator waiting for subscribers starts once matched
        self.warm_up = warm_up_estimator(self.params)
        self.get_logger().info(f'{self.estimator.name} kernels ready in {self.warm_up}')
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)

        self.received: Counter[str] = Counter()
        self.published: Counter[str] = Counter()
        self.gate = InputGate(self.params, frame_id=self.options.sensor_frame_id,
                              max_future_s=self.options.max_future_s if self.use_sim_time else None)
        self.restarts = 0
        self.last_restart = ''                  # the estimator's last restart and its reason
        self._degraded_at = -math.inf          # stamp of the last gap or rejection [s]
        self._counts_seen = 0
        self._alive_wall = dict.fromkeys(SENSOR_TOPICS, self._wall_s())
        self._stale: set[str] = set()
        self._last_diag_wall = -math.inf
        self.index = IndexCommand(self.options.index_attempts, self.options.index_retry_s,
                                  self.options.index_reply_timeout_s)
        self._clear()

        latched = heading_qos()
        self._heading_out = heading_msg(TimeMsg(), self.options.frame_id, 0.0, 0.0, 0.0)
        self._heading_deg_out = Float64()
        self._drift_out = Vector3Stamped()
        self._drift_out.header.frame_id = PLATFORM_FRAME
        self._heading_pub = self.create_publisher(Imu, HEADING_TOPIC, latched)
        self._heading_deg_pub = self.create_publisher(Float64, HEADING_DEG_TOPIC, latched)
        self._drift_pub = self.create_publisher(Vector3Stamped, DRIFT_TOPIC, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._index_client = self.create_client(Trigger, INDEX_SERVICE)
        self.create_service(Trigger, RESTART_SERVICE, self._on_restart)

        qos = sensor_qos(self.options.qos_depth)
        self.create_subscription(Vector3Stamped, TILT, self._on_tilt, qos)
        self.create_subscription(JointState, GIMBAL, self._on_gimbal, qos)
        self.create_subscription(Vector3Stamped, VELOCITY, self._on_velocity, qos)

        # rcl calls this from the /clock callback when sim time goes backwards
        self._jump_handle = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=False),
            post_callback=self._on_clock_jump)
        self._diag_timer = self.create_timer(self.options.diagnostics_period_s, self._on_diag_timer)
        self.create_timer(WALL_TICK_S, self._on_wall_timer, clock=self._wall)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.clock_guard = guard_clock(self)    # a negative /clock is refused, not a ValueError

        self.get_logger().info(
            f'alignment by {self.estimator.name} at latitude {self.params.latitude_deg} deg, '
            f'duration {self.params.duration_s:g} s, aligned below {self.params.aligned_sigma_deg:g} deg')
        if not self.use_sim_time:
            self.get_logger().warning(
                'use_sim_time is false: set it true with the simulator or a bag (--clock), or '
                'clock jumps cannot restart the alignment and timers follow the wall clock')

    # ------------------------------------------------------------------ state
    def _clear(self) -> None:
        """Forget everything of the current alignment (not the counters)."""
        self.gate.reset()
        self.samples = 0
        self.heading = math.nan                             # last published heading [rad]
        self.last_stamp_s = math.nan
        self.index.reset()
        self._generation = getattr(self, '_generation', 0) + 1

    def _wall_s(self) -> float:
        return self._wall.now().nanoseconds * 1e-9

    def _clock_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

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
        # the first turn's start (turn_started), not the latest's
        return self.params.duration_s + self.index.late_s(self.estimator.turn_started,
                                                          self.estimator.elapsed)

    @property
    def rejected(self) -> Counter:
        """Messages and measurements not used since the node started, by reason: the input
        gate's (``core.readings``) and the filter's innovation gate (``innovation``)."""
        out = Counter(self.gate.rejected)
        out.update(getattr(self.estimator, 'rejected', Counter()))
        return +out                         # only the reasons that happened

    @property
    def rejected_samples(self) -> int:
        """Sensor messages rejected since the node started (all reasons)."""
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
        return bool(np.any(getattr(self.estimator, 'inconsistent', False)))

    @property
    def degraded(self) -> bool:
        """A gap or a rejected input within the last DEGRADED_HOLD_S of stamps."""
        return self.last_stamp_s - self._degraded_at <= DEGRADED_HOLD_S

    # ------------------------------------------------------------------ input
    def _on_tilt(self, msg: Vector3Stamped) -> None:
        self._receive(TILT, msg.header, (msg.vector.x, msg.vector.y))

    def _on_velocity(self, msg: Vector3Stamped) -> None:
        self._receive(VELOCITY, msg.header, (msg.vector.x, msg.vector.y))

    def _on_gimbal(self, msg: JointState) -> None:
        values = joint_values(msg, GIMBAL_JOINT)
        if values is None:
            self.received[GIMBAL] += 1
            self.gate.rejected['malformed'] += 1
            self.gate.last_detail = f"malformed: no angle and rate of joint '{GIMBAL_JOINT}'"
            self._log_rejection(GIMBAL, 'malformed')
            return
        self._receive(GIMBAL, msg.header, values)

    def _log_rejection(self, topic: str, reason: str) -> None:
        n = self.gate.rejected[reason]
        self._degraded_at = self.last_stamp_s if math.isfinite(self.last_stamp_s) else self._degraded_at
        if n == 1 or n % 100 == 0:
            self.get_logger().warning(f'{topic}: message rejected ({self.gate.last_detail}); '
                                      f'{n} {reason} so far')

    def _receive(self, topic: str, header, values: tuple) -> None:
        """Give one sensor message to the input gate; feed the sample it completes."""
        self.received[topic] += 1
        before = sum(self.gate.rejected.values())
        now = self.get_clock().now().nanoseconds if self.use_sim_time else None
        readings = self.gate.offer(ROLE[topic], stamp_ns(header.stamp), header.frame_id, values, now)
        if sum(self.gate.rejected.values()) != before:
            reason = self.gate.last_detail.split(':', 1)[0]
            self._log_rejection(topic, reason)
            return
        self._alive_wall[topic] = self._wall_s()
        if readings is not None:
            self._feed(readings)

    def _feed(self, r: Readings) -> None:
        """Feed one complete sample to the estimator and publish what it gives."""
        before = (self.phase, self.result)
        restarts = self.estimator.restarts
        gated = self.rejected['innovation']
        r.feed(self.estimator)
        if self.rejected['innovation'] != gated:
            self._degraded_at = r.t
            n = self.rejected['innovation']
            if gated == 0 or n // 100 != gated // 100:
                self.get_logger().warning(f'measurement rejected by the innovation gate at t = {r.t:.1f} s '
                                          f'(beyond {self.params.innovation_gate:g} sigma); {n} so far')
        self.samples += 1
        self.last_stamp_s = r.t
        if self.gate.gaps != self._counts_seen:            # the gate saw a gap before this sample
            self._counts_seen = self.gate.gaps
            self._degraded_at = r.t
            self.get_logger().warning(f'{self.gate.missing} samples missing so far ({self.gate.gaps} gaps); '
                                      f'the estimator propagates over the gap')
        for event in self.estimator.events:
            # a lost estimate is an error; a gap or an inconsistency restarts by design
            # (one call site per severity: rclpy refuses two severities from one line)
            if 'not finite' in event:
                self.get_logger().error(f'alignment {event}')
            else:
                self.get_logger().warning(f'alignment {event}')
            self.last_restart = event
        self.estimator.events.clear()
        if self.estimator.restarts != restarts:
            self.restarts += 1
            self.samples = 1 if self.estimator.t0 is not None else 0
            self.index.reset()
            self._generation += 1
        self._log_index(self.index.seen_after_giving_up(self.estimator.last_turn_started))
        if self.estimator.wants_index():
            self.index.want(self.estimator.elapsed)
        if self.index.wanted:
            self._command_index()
        # the sample's own stamp, whatever it is: rclpy's Time refuses a negative one
        # (ValueError), and a stamp the input gate let through must not end the node
        sec, nanosec = divmod(r.stamp_ns, 1_000_000_000)
        self._publish_estimate(TimeMsg(sec=sec, nanosec=nanosec), r.gimbal_angle)
        if (self.phase, self.result) != before:
            self._on_phase_change(*before)

    # ------------------------------------------------------------------ index
    def _command_index(self) -> None:
        """Call ``platform/index`` unless a call is out or a retry is not yet due.

        The rules are :class:`~gyrocompass_ros.core.index_command.IndexCommand`'s: retries
        are timed by the estimator's elapsed (sample) time, the reply deadline by the node
        clock (``/clock`` on sim time) and the wall clock; a call without a reply
        ``index_reply_timeout_s`` after it was sent is abandoned and retried at once; a turn
        the gimbal shows after the request counts as commanded even if its reply was lost.
        """
        ix = self.index
        now = self.estimator.elapsed
        step = ix.due(now, self.estimator.last_turn_started, self._clock_s(), self._wall_s())
        if step.abandon is not None:
            self._index_client.remove_pending_request(step.abandon)
        self._log_index(step.logs)
        if not step.send:
            return
        if not self._index_client.service_is_ready():
            self._log_index(ix.on_unavailable(now))
            return
        generation = self._generation
        clock_s, wall_s = self._clock_s(), self._wall_s()
        future = self._index_client.call_async(Trigger.Request())
        self._log_index(ix.on_sent(future, self.last_stamp_s, now, clock_s, wall_s))
        future.add_done_callback(lambda f: self._on_index_reply(f, generation))

    def _on_index_reply(self, future, generation: int) -> None:
        if generation != self._generation or future is not self.index.call:
            return      # an answer to a call before the restart, or one given up as lost
        reply = future.result()
        self._log_index(self.index.on_reply(future, reply is not None and reply.success,
                                            reply.message if reply is not None else None,
                                            self.estimator.elapsed))

    def _log_index(self, logs: Sequence[Log]) -> None:
        """Log the state machine's lines; a give-up (the error line) is reported at once."""
        log = self.get_logger()
        for line in logs:
            # one call site per severity: rclpy refuses two severities from one line
            if line.level == 'error':
                log.error(line.message)
            elif line.level == 'warning':
                log.warning(line.message)
            else:
                log.info(line.message)
        if any(line.level == 'error' for line in logs):
            self._publish_diagnostics()

    # ------------------------------------------------------------------ output
    def _publish_estimate(self, stamp, gimbal: np.ndarray) -> None:
        """Heading, heading_deg and drift of this sample, once an estimate exists."""
        est = self.estimator
        heading = float(est.heading(gimbal)[0])
        sigma = float(est.azimuth_sigma[0])
        # an estimate exists once the heading is a number and its sigma below the
        # estimators' "no estimate" value (the Kalman filters' first sample has u = 0)
        if math.isfinite(heading) and sigma < UNALIGNED_SIGMA:
            self.heading = heading
            if not self.aligned:
                sigma = max(sigma, math.radians(self.options.unaligned_sigma_deg))
            rp = math.radians(self.options.roll_pitch_sigma_deg) ** 2
            # one message per topic, filled again at every sample (publishing copies it)
            self._heading_pub.publish(heading_msg(stamp, self.options.frame_id, heading,
                                                  sigma ** 2, rp, self._heading_out))
            self._heading_deg_out.data = heading_deg(heading)
            self._heading_deg_pub.publish(self._heading_deg_out)
            self.published[HEADING_TOPIC] += 1
            self.published[HEADING_DEG_TOPIC] += 1
        dx, dy = est.drift[0].tolist()
        if math.isfinite(dx) and math.isfinite(dy):
            msg = self._drift_out
            msg.header.stamp = stamp
            # z is NaN, "not provided": the estimator interface gives the horizontal drifts
            # only (the azimuth drift is held by the azimuth loop); 0 would claim it is zero
            msg.vector.x, msg.vector.y, msg.vector.z = dx, dy, math.nan
            self._drift_pub.publish(msg)
            self.published[DRIFT_TOPIC] += 1

    def _on_phase_change(self, phase: str, result: str) -> None:
        """Log a change of phase or result (from ``phase``, ``result``) and report it at once."""
        est, log = self.estimator, self.get_logger()
        if self.phase != phase:
            log.info(f'phase {phase} -> {self.phase} at t = {self.last_stamp_s:.1f} s')
        if self.result != result and self.result == 'aligned':
            log.info(f'aligned at t = {self.last_stamp_s:.1f} s (after {est.time_aligned:.1f} s): '
                     f'heading {heading_deg(self.heading):.3f} deg, sigma '
                     f'{math.degrees(est.azimuth_sigma[0]):.3f} deg')
        elif self.result != result and self.result == 'failed':
            log.error(f'not aligned within {self.deadline_s:g} s (duration_s): sigma '
                      f'{math.degrees(est.azimuth_sigma[0]):.3g} deg > aligned_sigma_deg = '
                      f'{self.params.aligned_sigma_deg:g}')
        self._publish_diagnostics()

    def stale_topics(self) -> list[str]:
        """Sensor topics without a usable message for ``stale_timeout_s`` of stamp time
        while others arrive, or for ``stale_wall_timeout_s`` of wall time."""
        o = self.options
        wall = self._wall_s()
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

    def _check_stale(self) -> bool:
        """Update the stale set, log changes; True if it changed."""
        stale = set(self.stale_topics())
        if stale == self._stale:
            return False
        for topic in sorted(stale - self._stale):
            why = (f'no usable message for {self.options.stale_timeout_s:g} s (sim) or '
                   f'{self.options.stale_wall_timeout_s:g} s (wall)')
            # a stream that stops after the result (a finite simulation, a bag's end) is
            # not an error: the result stands.  One call site per severity: rclpy raises
            # ValueError when one call site logs at two severities (issue 18)
            if self.aligned:
                self.get_logger().warning(f'{topic} is stopped: {why}')
            else:
                self.get_logger().error(f'{topic} is stale: {why}')
        for topic in sorted(self._stale - stale):
            self.get_logger().info(f'{topic} is back')
        self._stale = stale
        return True

    def snapshot(self) -> AlignmentSnapshot:
        """What the status is made of, now."""
        est = self.estimator
        return AlignmentSnapshot(
            method=self.params.method, kalman_variant=self.params.kalman_variant,
            phase=self.phase, result=self.result, deadline_s=self.deadline_s,
            samples=self.samples, stamp_s=self.last_stamp_s, heading=self.heading,
            sigma=est.azimuth_sigma[0], elapsed=est.elapsed, time_aligned=est.time_aligned,
            drift=est.drift[0], drift_sigma=est.drift_sigma[0], rejected=self.rejected,
            rejected_samples=self.rejected_samples, gaps=self.gate.gaps, missing=self.gate.missing,
            inconsistent=self.inconsistent, degraded=self.degraded,
            estimator_restarts=est.restarts, last_restart=self.last_restart,
            unmatched=self.unmatched, stale=sorted(self._stale),
            index_given_up=self.index.given_up, index_status=self.index.status,
            restarts=self.restarts)

    def diagnostic_status(self) -> DiagnosticStatus:
        """The ``alignment`` status: level, one-line message and the key/values
        (:func:`~gyrocompass_ros.core.alignment_status.alignment_status`)."""
        level, message, values = alignment_status(self.snapshot())
        return DiagnosticStatus(level=bytes([level]), name=STATUS_NAME, message=message,
                                hardware_id=self.get_fully_qualified_name(),
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray(status=[self.diagnostic_status()])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)
        self.published[DIAGNOSTICS_TOPIC] += 1
        self._last_diag_wall = self._wall_s()

    def _on_diag_timer(self) -> None:
        self._check_stale()
        self._publish_diagnostics()

    def _on_wall_timer(self) -> None:
        """While the clock stands still the node-clock timer does not fire: report anyway."""
        changed = self._check_stale()
        if changed or self._wall_s() - self._last_diag_wall >= WALL_TICK_S:
            self._publish_diagnostics()

    # ------------------------------------------------------------------ restart
    def restart(self, reason: str) -> None:
        """Start the alignment again: reset (or rebuild, if parameters changed) the
        estimator, clear the buffers and the schedule; one log line."""
        params = read_schema(self, AlignmentParams)
        if params != self.params:
            self.params = params
            self.estimator = make_estimator(params)
            self.gate.limits = Plausibility.from_params(params)
            self.gate.step_s = params.step_s
        else:
            self.estimator.reset()
        self.restarts += 1
        self._clear()
        self._alive_wall = dict.fromkeys(SENSOR_TOPICS, self._wall_s())
        self.get_logger().warning(f'alignment restarted ({reason}); waiting for samples')
        self._check_stale()
        self._publish_diagnostics()

    def _on_clock_jump(self, jump) -> None:
        if jump.clock_change in (ClockChange.ROS_TIME_ACTIVATED, ClockChange.ROS_TIME_DEACTIVATED):
            return
        self.restart(f'/clock jumped back {-jump.delta.nanoseconds * 1e-9:.1f} s to '
                     f'{self._clock_s():.1f} s')

    def _on_restart(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.restart('alignment/restart called')
        response.success = True
        response.message = f'alignment by {self.estimator.name} restarted; waiting for samples'
        return response

    def _on_parameters_set(self, parameters) -> None:
        """Node options apply at once; estimator parameters at the next restart."""
        if any(p.name in AlignmentNodeParams.field_map() for p in parameters):
            period = self.options.diagnostics_period_s
            self.options = read_schema(self, AlignmentNodeParams)
            self.index.configure(self.options.index_attempts, self.options.index_retry_s,
                                 self.options.index_reply_timeout_s)
            if self.options.diagnostics_period_s != period:
                self.destroy_timer(self._diag_timer)
                self._diag_timer = self.create_timer(self.options.diagnostics_period_s,
                                                     self._on_diag_timer)
        changed = [p for p in parameters if p.name in AlignmentParams.field_map()]
        if changed:
            self.get_logger().info(', '.join(f'{p.name} = {p.value}' for p in changed)
                                   + ' take effect at the next restart')


def main(args=None) -> int:
    """Run the node (with ``input:=imu`` a strapdown IMU's: ``nodes/strapdown_alignment.py``); a
    refused start-up parameter is one error line and exit status 1."""
    from gyrocompass_ros.nodes.strapdown_alignment import AlignmentWithInput
    return run_node(AlignmentWithInput(AlignmentNode, args), NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
