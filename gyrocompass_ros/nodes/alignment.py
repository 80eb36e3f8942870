"""ROS 2 node ``alignment``: azimuth alignment (true north) of the platform (DESIGN.md §4).

The node is the ROS adapter of :class:`~gyrocompass_ros.core.session.AlignmentSession`
(the input gate, the estimator, the turn commanding, the counters, the stale and
degraded tracking; the integrity stress matrix drives the same session over the model):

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
and ``kalman_variant`` are read-only) and of
:class:`~gyrocompass_ros.core.params.AlignmentNodeParams` (at once).
"""
from __future__ import annotations

import math
import sys
from collections import Counter
from typing import Any, Sequence

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from gyrocompass_ros.contract import (ALIGNMENT_STATUS, ALIGNMENT_TOPICS, DIAGNOSTICS_TOPIC,
                                      DRIFT_TOPIC, GIMBAL_JOINT, GIMBAL_TOPIC, HEADING_DEG_TOPIC,
                                      HEADING_TOPIC, INDEX_SERVICE, PLATFORM_FRAME,
                                      RESTART_SERVICE, TILT_TOPIC, VELOCITY_TOPIC, joint_values,
                                      stamp_ns)
from gyrocompass_ros.core.alignment_status import AlignmentSnapshot, alignment_status
from gyrocompass_ros.core.angles import heading_deg
from gyrocompass_ros.core.index_command import Log
from gyrocompass_ros.core.params import AlignmentNodeParams, AlignmentParams
from gyrocompass_ros.core.readings import GIMBAL, TILT, VELOCITY
from gyrocompass_ros.core.rep103 import heading_to_quaternion
from gyrocompass_ros.core.session import AlignmentSession, Estimate
from gyrocompass_ros.core.warmup import warm_up_estimator
from gyrocompass_ros.nodes.lifecycle import guard_clock, on_clock_jump_back, run_node
from gyrocompass_ros.nodes.options import NODE_SCHEMAS
from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos
from gyrocompass_ros.nodes.ros_params import apply_parameters_set, declare_schema, read_schema, retimed

__all__ = ['AlignmentNode', 'AlignmentNodeParams', 'heading_msg', 'main']

NODE_NAME = 'alignment'
STATUS_NAME = ALIGNMENT_STATUS
OUTPUT_TOPICS = ALIGNMENT_TOPICS
WALL_TICK_S = 1.0          # wall period of the stale check while the clock stands still
MIN_VARIANCE = 1e-12       # rad^2; a covariance entry is never zero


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


def _of_session(name: str, doc: str) -> property:
    return property(lambda self: getattr(self.session, name), doc=doc)


class _IndexClient:
    """The session's :class:`~gyrocompass_ros.core.session.Turns`: the ``platform/index`` client."""

    def __init__(self, node: AlignmentNode):
        self._node = node

    def ready(self) -> bool:
        return self._node._index_client.service_is_ready()

    def send(self) -> Any:
        # the reply comes through the executor, never before this callback has returned
        node, generation = self._node, self._node.session.generation
        future = node._index_client.call_async(Trigger.Request())
        future.add_done_callback(lambda f: node._on_index_reply(f, generation))
        return future

    def abandon(self, call: Any) -> None:
        self._node._index_client.remove_pending_request(call)


class AlignmentNode(Node):
    """The azimuth alignment as a ROS 2 node; keyword arguments go to ``Node``.

    The alignment itself is :attr:`session`
    (:class:`~gyrocompass_ros.core.session.AlignmentSession`); the node subscribes, converts,
    publishes, logs what the session queues and serves ``alignment/restart``.

    Attributes
    ----------
    session : gyrocompass_ros.core.session.AlignmentSession
        The estimator, the input gate, the turn commanding, the counters.
    published : collections.Counter
        Messages published per output topic.

    Raises
    ------
    ParameterError
        A start-up parameter value is refused; the message names the parameter.
    """

    SCHEMAS = NODE_SCHEMAS[NODE_NAME]
    USAGE = """Azimuth alignment (true north) of the platform by gyrocompassing.  Subscribes
platform/tilt, platform/integrator_velocity, platform/gimbal (run it with
use_sim_time:=true), commands the 180 deg turn through platform/index, and publishes
alignment/heading (sensor_msgs/Imu, REP-103, covariance in rad^2),
alignment/heading_deg, alignment/gyro_drift and /diagnostics; service
alignment/restart.  Estimator parameters set at runtime take effect at the next
restart, node options at once."""

    # what the session knows, as the node's own (tests, the main job and the benchmarks read them)
    estimator = _of_session('estimator', 'The estimator being fed (rebuilt at a restart if parameters '
                                         'changed).')
    gate = _of_session('gate', 'The input gate (core.readings.InputGate).')
    index = _of_session('index', 'The turn commanding (core.index_command.IndexCommand).')
    params = _of_session('params', 'The alignment parameters in use (core.params.AlignmentParams).')
    received = _of_session('received', 'Messages received per sensor topic.')
    rejected = _of_session('rejected', 'Rejected messages and measurements by reason, since the start.')
    rejected_samples = _of_session('rejected_samples', 'Sensor messages rejected since the start.')
    samples = _of_session('samples', 'Samples fed since the last restart.')
    unmatched = _of_session('unmatched', 'Samples dropped for a missing partner message.')
    pending = _of_session('pending', 'Incomplete samples waiting for their partner messages.')
    restarts = _of_session('restarts', 'Restarts since the start.')
    last_restart = _of_session('last_restart', "The estimator's last restart and its reason.")
    last_stamp_s = _of_session('last_stamp_s', 'Stamp of the last sample fed [s].')
    phase = _of_session('phase', "``waiting`` before the first sample, then the estimator's phase.")
    aligned = _of_session('aligned', 'The estimator says aligned.')
    result = _of_session('result', '``aligned``, ``failed`` or ``aligning``.')
    heading = property(lambda self: float(self.session.heading[0]), doc='Last published heading [rad].')

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        params = declare_schema(self, AlignmentParams)
        self.options = declare_schema(self, AlignmentNodeParams)
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.published: Counter[str] = Counter()
        self._last_diag_wall = -math.inf
        self.session = self._make_session(params)
        # compile the estimator's kernels, or load them from numba's cache, before any
        # subscription exists: a simulator waiting for subscribers starts once matched
        self.warm_up = warm_up_estimator(params)
        self.get_logger().info(f'{self.estimator.name} kernels ready in {self.warm_up}')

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

        self._subscribe(sensor_qos(self.options.qos_depth))

        self._jump_handle = on_clock_jump_back(self, self._on_clock_jump)
        self._diag_timer = self.create_timer(self.options.diagnostics_period_s, self._on_diag_timer)
        self.create_timer(WALL_TICK_S, self._on_wall_timer, clock=self._wall)
        # a held sample is used once the streams are quiet (their end, or a live sensor between samples)
        self.create_timer(max(self.options.hold_wall_s / 2, 0.01), self._on_hold_timer, clock=self._wall)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.clock_guard = guard_clock(self)    # a negative /clock is refused, not a ValueError

        self.get_logger().info(
            f'alignment by {self.estimator.name} at latitude {params.latitude_deg} deg, '
            f'duration {params.duration_s:g} s, aligned below {params.aligned_sigma_deg:g} deg')
        if not self.use_sim_time:
            self.get_logger().warning(
                'use_sim_time is false: set it true with the simulator or a bag (--clock), or '
                'clock jumps cannot restart the alignment and timers follow the wall clock')

    # ------------------------------------------------------------------ the input's two parts
    # (the session and the subscriptions that feed it: another input brings its own pair)
    def _make_session(self, params: AlignmentParams) -> AlignmentSession:
        return AlignmentSession(params, self.options, clock=lambda: self._clock_s(),
                                wall=lambda: self._wall_s(), future_check=self.use_sim_time,
                                turns=_IndexClient(self))

    def _subscribe(self, qos) -> None:
        self.create_subscription(Vector3Stamped, TILT_TOPIC, self._on_tilt, qos)
        self.create_subscription(JointState, GIMBAL_TOPIC, self._on_gimbal, qos)
        self.create_subscription(Vector3Stamped, VELOCITY_TOPIC, self._on_velocity, qos)

    def _wall_s(self) -> float:
        return self._wall.now().nanoseconds * 1e-9

    def _clock_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _emit(self) -> None:
        """Log what the session queued; report the status if it asks to."""
        self._log(self.session.take_logs())
        if self.session.take_report():
            self._publish_diagnostics()

    def _log(self, logs: Sequence[Log]) -> None:
        log = self.get_logger()
        for line in logs:
            # one call site per severity: rclpy refuses two severities from one line
            if line.level == 'error':
                log.error(line.message)
            elif line.level == 'warning':
                log.warning(line.message)
            else:
                log.info(line.message)

    # ------------------------------------------------------------------ input
    def _on_tilt(self, msg: Vector3Stamped) -> None:
        self._receive(TILT, msg.header, (msg.vector.x, msg.vector.y))

    def _on_velocity(self, msg: Vector3Stamped) -> None:
        self._receive(VELOCITY, msg.header, (msg.vector.x, msg.vector.y))

    def _on_gimbal(self, msg: JointState) -> None:
        self._receive(GIMBAL, msg.header, joint_values(msg, GIMBAL_JOINT))   # None: malformed

    def _receive(self, role: str, header, values) -> None:
        """Give one sensor message to the session; publish the estimate of a sample it releases."""
        now = self.get_clock().now().nanoseconds if self.use_sim_time else None
        self._publish_estimate(self.session.offer(role, stamp_ns(header.stamp), header.frame_id, values, now))
        self._emit()

    def _on_hold_timer(self) -> None:
        self._publish_estimate(self.session.release_quiet())
        self._emit()

    # ------------------------------------------------------------------ index
    def _command_index(self) -> None:
        """Call ``platform/index`` unless a call is out or a retry is not yet due
        (:meth:`~gyrocompass_ros.core.session.AlignmentSession.command_index`)."""
        self.session.command_index()
        self._emit()

    def _on_index_reply(self, future, generation: int) -> None:
        if not self.session.is_current_call(future, generation):
            return      # an answer to a call before the restart, or one given up as lost
        reply = future.result()
        self.session.on_index_reply(future, generation, reply is not None and reply.success,
                                    reply.message if reply is not None else None)
        self._emit()

    # ------------------------------------------------------------------ output
    def _publish_estimate(self, estimate: Estimate | None) -> None:
        """Heading, heading_deg and drift of the sample the estimate is of, once an
        estimate exists."""
        if estimate is None:
            return
        # the sample's own stamp, whatever it is: rclpy's Time refuses a negative one
        # (ValueError), and a stamp the input gate let through must not end the node
        sec, nanosec = divmod(estimate.stamp_ns, 1_000_000_000)
        stamp = TimeMsg(sec=sec, nanosec=nanosec)
        if estimate.exists[0]:
            heading, sigma = float(estimate.heading[0]), float(estimate.sigma[0])
            rp = math.radians(self.options.roll_pitch_sigma_deg) ** 2
            # one message per topic, filled again at every sample (publishing copies it)
            self._heading_pub.publish(heading_msg(stamp, self.options.frame_id, heading,
                                                  sigma ** 2, rp, self._heading_out))
            self._heading_deg_out.data = heading_deg(heading)
            self._heading_deg_pub.publish(self._heading_deg_out)
            self.published[HEADING_TOPIC] += 1
            self.published[HEADING_DEG_TOPIC] += 1
        dx, dy = estimate.drift[0].tolist()
        if math.isfinite(dx) and math.isfinite(dy):
            msg = self._drift_out
            msg.header.stamp = stamp
            # z is NaN, "not provided": the estimator interface gives the horizontal drifts
            # only (the azimuth drift is held by the azimuth loop); 0 would claim it is zero
            msg.vector.x, msg.vector.y, msg.vector.z = dx, dy, math.nan
            self._drift_pub.publish(msg)
            self.published[DRIFT_TOPIC] += 1

    def snapshot(self) -> AlignmentSnapshot:
        """What the status is made of, now."""
        return self.session.snapshot()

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
        self.session.check_stale()
        self._emit()
        self._publish_diagnostics()

    def _on_wall_timer(self) -> None:
        """While the clock stands still the node-clock timer does not fire: report anyway."""
        changed = self.session.check_stale()
        self._emit()
        if changed or self._wall_s() - self._last_diag_wall >= WALL_TICK_S:
            self._publish_diagnostics()

    # ------------------------------------------------------------------ restart
    def restart(self, reason: str) -> None:
        """Start the alignment again with the current parameters (the estimator rebuilt if
        they changed); one log line, the status reported."""
        self.session.restart(reason, read_schema(self, AlignmentParams))
        self._emit()

    def _on_clock_jump(self, jump) -> None:
        self.restart(f'/clock jumped back {-jump.delta.nanoseconds * 1e-9:.1f} s to '
                     f'{self._clock_s():.1f} s')

    def _on_restart(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.restart('alignment/restart called')
        response.success = True
        response.message = f'alignment by {self.estimator.name} restarted; waiting for samples'
        return response

    def _on_parameters_set(self, parameters) -> None:
        """Node options apply at once; estimator parameters at the next restart."""
        apply_parameters_set(self, parameters, AlignmentNodeParams, (AlignmentParams,), self._set_options)

    def _set_options(self, options: AlignmentNodeParams) -> None:
        self.options = options
        self.session.configure(options)
        self._diag_timer = retimed(self, self._diag_timer, options.diagnostics_period_s, self._on_diag_timer)


def main(args=None) -> int:
    """Run the node (with ``input:=imu`` a strapdown IMU's: ``nodes/strapdown_alignment.py``); a
    refused start-up parameter is one error line and exit status 1."""
    from gyrocompass_ros.nodes.strapdown_alignment import AlignmentWithInput
    return run_node(AlignmentWithInput(AlignmentNode, args), NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
