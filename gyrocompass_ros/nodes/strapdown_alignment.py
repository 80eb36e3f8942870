"""The ``alignment`` node's strapdown input (``input:=imu``): north finding with a parked IMU.

The ROS adapter of :class:`~gyrocompass_ros.core.strapdown.session.StrapdownSession` (which
does the checking, batching, quirks, estimator and status, without ROS):

1. subscribe ``imu/data_raw`` (sensor_msgs/Imu, REP-145; remap it to a driver's topic, e.g.
   ``-r imu/data_raw:=/imu/data``) serialized, and take every message waiting at each
   callback (``take_message`` in a loop: one executor round per batch, not per message; at
   200 Hz and 50x the node gets 10,000 a second), decoded as one array
   (:func:`~gyrocompass_ros.core.strapdown.wire.decode_imu`);
2. hand the batch to the session; publish, for every filter step it completed (1 s of stamps by
   default), stamped with its last sample: ``alignment/heading`` (sensor_msgs/Imu, REP-103 ENU
   quaternion with roll and pitch estimated, covariance in rad^2: roll, pitch, yaw),
   ``alignment/heading_deg`` and ``alignment/gyro_drift`` (the estimated gyro bias, IMU axes);
3. ask for the rotations about the vertical: ``turntable/rotate`` (std_srvs/Trigger) when a
   turntable serves it, else a warning in the log and in ``/diagnostics`` that the vehicle
   should be turned now; either way the turn is found from the gyros;
4. ``/diagnostics`` (status ``alignment``: the platform alignment's levels and key/values plus
   the strapdown ones) every ``diagnostics_period_s`` of node-clock time, on changes, and once a
   wall second while the clock stands still.

The mounting relative to ``base_link`` comes from ``mount_roll_deg`` / ``mount_pitch_deg`` /
``mount_yaw_deg`` (tf2's Python package is not among the wheels, so ``/tf_static`` is not read).
"""
from __future__ import annotations

import math
import sys
from collections import Counter

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from gyrocompass_ros.contract import (ALIGNMENT_STATUS, DIAGNOSTICS_TOPIC, DRIFT_TOPIC, HEADING_DEG_TOPIC,
                                      HEADING_TOPIC, IMU_TOPIC, RESTART_SERVICE,
                                      TURNTABLE_SERVICE)
from gyrocompass_ros.core.angles import heading_deg
from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams
from gyrocompass_ros.core.strapdown.session import Estimate, ImuInputParams, StrapdownSession
from gyrocompass_ros.core.strapdown.wire import decode_imu
from gyrocompass_ros.nodes.qos import heading_qos, sensor_qos
from gyrocompass_ros.nodes.lifecycle import guard_clock, on_clock_jump_back
from gyrocompass_ros.nodes.options import StrapdownNodeParams
from gyrocompass_ros.nodes.ros_params import apply_parameters_set, declare_schema, read_schema, retimed

NODE_NAME = 'alignment'
WALL_TICK_S = 1.0
MIN_VARIANCE = 1e-12
MAX_BATCH = 20000          # messages taken in one callback at most




def heading_msg(e: Estimate, frame_id: str, msg: Imu | None = None) -> Imu:
    """``sensor_msgs/Imu`` of an estimate: REP-103 quaternion (roll, pitch and yaw), covariance
    diag(roll, pitch, yaw variance) [rad^2]; rates and accelerations marked not provided."""
    if msg is None:
        msg = Imu()
        msg.angular_velocity_covariance[0] = -1.0
        msg.linear_acceleration_covariance[0] = -1.0
    sec, nanosec = divmod(int(e.stamp_ns), 1_000_000_000)
    msg.header.stamp = TimeMsg(sec=sec, nanosec=nanosec)
    msg.header.frame_id = frame_id
    o = msg.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in e.quaternion)
    cov = msg.orientation_covariance
    cov[0] = max(e.roll_sigma ** 2, MIN_VARIANCE)
    cov[4] = max(e.pitch_sigma ** 2, MIN_VARIANCE)
    cov[8] = max(e.sigma ** 2, MIN_VARIANCE)
    return msg


class StrapdownAlignmentNode(Node):
    """The alignment of a strapdown IMU as a ROS 2 node (``alignment`` with ``input:=imu``).

    Attributes
    ----------
    session : StrapdownSession
    received, published : Counter of messages per topic
    batches : int, callbacks that took IMU messages (received / batches: the batching)
    """

    SCHEMAS = (StrapdownAlignmentParams, ImuInputParams, StrapdownNodeParams)
    USAGE = """North finding with a parked strapdown IMU (input:=imu): subscribes imu/data_raw
(sensor_msgs/Imu, REP-145; remap it to your driver's topic), run it with
use_sim_time:=true on a simulator or a bag; asks for the rotations through
turntable/rotate (or tells you in the log and /diagnostics when to turn the vehicle),
and publishes alignment/heading (REP-103 with roll and pitch, covariance in rad^2),
alignment/heading_deg, alignment/gyro_drift and /diagnostics; service alignment/restart."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.params = declare_schema(self, StrapdownAlignmentParams)
        self.input = declare_schema(self, ImuInputParams)
        self.options = declare_schema(self, StrapdownNodeParams)
        self.use_sim_time = bool(self.get_parameter('use_sim_time').value)
        self.warm_up = warm_up_session(self.params)
        self.get_logger().info(f'{self.params.method} kernels ready in {self.warm_up:.2f} s')
        self.session = StrapdownSession(self.params, self.input)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.received: Counter[str] = Counter()
        self.published: Counter[str] = Counter()
        self.batches = 0
        self._alive_wall = self._wall_s()
        self._stale: list[str] = []
        self._last_diag_wall = -math.inf
        self._level = None
        self._rotation_call = None
        self._rotation_sent_at = None
        self._generation = 0

        latched = heading_qos()
        self._heading_out = Imu()
        self._heading_out.angular_velocity_covariance[0] = -1.0
        self._heading_out.linear_acceleration_covariance[0] = -1.0
        self._deg_out = Float64()
        self._drift_out = Vector3Stamped()
        self._drift_out.header.frame_id = self.input.imu_frame_id or 'imu_link'
        self._heading_pub = self.create_publisher(Imu, HEADING_TOPIC, latched)
        self._heading_deg_pub = self.create_publisher(Float64, HEADING_DEG_TOPIC, latched)
        self._drift_pub = self.create_publisher(Vector3Stamped, DRIFT_TOPIC, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._rotate_client = self.create_client(Trigger, TURNTABLE_SERVICE)
        self.create_service(Trigger, RESTART_SERVICE, self._on_restart)
        self.imu_topic = self.resolve_topic_name(IMU_TOPIC)
        self._sub = self.create_subscription(Imu, IMU_TOPIC, self._on_imu, sensor_qos(self.options.qos_depth),
                                             raw=True)
        self._jump_handle = on_clock_jump_back(self, self._on_clock_jump)
        self._diag_timer = self.create_timer(self.options.diagnostics_period_s, self._on_diag_timer)
        self.create_timer(WALL_TICK_S, self._on_wall_timer, clock=self._wall)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.clock_guard = guard_clock(self)
        self.get_logger().info(
            f'strapdown alignment by {self.params.method} of {self.imu_topic} (frame '
            f"'{self.input.imu_frame_id or 'any'}', {self.params.sample_rate_hz:g} Hz) at latitude "
            f'{self.params.latitude_deg} deg; {self.input.rotation_count} rotation(s) from '
            f'{self.input.rotation_time_s:g} s through {self.resolve_service_name(TURNTABLE_SERVICE)} '
            'or by hand')
        if not self.use_sim_time:
            self.get_logger().info('use_sim_time is false: the wall clock times the diagnostics (a live IMU)')

    def _wall_s(self) -> float:
        return self._wall.now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ input
    def _on_imu(self, data: bytes) -> None:
        """The message the executor took, and every one waiting behind it, as one batch."""
        msgs = [data]
        handle = self._sub.handle
        with handle:
            while len(msgs) < MAX_BATCH:
                taken = handle.take_message(Imu, True)
                if taken is None:
                    break
                msgs.append(taken[0])
        self.batches += 1
        self.received[IMU_TOPIC] += len(msgs)
        fed = self.session.samples
        estimates = self.session.offer(decode_imu(msgs))
        if self.session.samples != fed:
            self._alive_wall = self._wall_s()
        for e in estimates:
            self._publish(e)
        self._drain_events()
        if estimates:
            self._rotations()
            self._report_if_changed()

    def _drain_events(self) -> None:
        log = self.get_logger()
        for level, line in self.session.events:
            # one call site per severity: rclpy refuses two severities from one line
            if level == 'error':
                log.error(line)
            elif level == 'warning':
                log.warning(line)
            else:
                log.info(line)
        self.session.events.clear()

    # ------------------------------------------------------------------ rotations
    def _rotations(self) -> None:
        s = self.session
        plan = s.plan
        elapsed = s.estimator.elapsed
        j = plan.current
        # a call without a reply is lost after rotation_retry_s of alignment time *and* of wall time: at
        # 50x 5 s of stamps are 0.1 s of wall time, less than a busy graph may take to answer
        if j is not None and plan.state[j] == 'requested' and self._rotation_sent_at is not None \
                and elapsed - self._rotation_sent_at > self.input.rotation_retry_s \
                and self._wall_s() - self._rotation_sent_wall > self.input.rotation_retry_s:
            self._rotate_client.remove_pending_request(self._rotation_call)
            self._rotation_call = None
            self._rotation_failed(j, 'no reply')
        j = s.rotation_due()
        if j is None:
            return
        if not self._rotate_client.service_is_ready():
            plan.state[j] = 'asked'
            self.get_logger().warning(
                f'no turntable ({self.resolve_service_name(TURNTABLE_SERVICE)} not available): '
                f'turn the vehicle '
                f'{self.input.rotation_angle_deg:g} deg about the vertical now (rotation {j + 1} of '
                f'{len(plan.times)}, alignment time {elapsed:.1f} s); the turn is found from the gyros')
            self._publish_diagnostics()
            return
        plan.state[j] = 'requested'
        plan.attempts += 1
        self._rotation_sent_at = elapsed
        self._rotation_sent_wall = self._wall_s()
        generation = self._generation
        self._rotation_call = self._rotate_client.call_async(Trigger.Request())
        self.get_logger().info(f'asking the turntable for rotation {j + 1} of {len(plan.times)} at alignment '
                               f'time {elapsed:.1f} s (attempt {plan.attempts})')
        self._rotation_call.add_done_callback(lambda f: self._on_rotate_reply(f, j, generation))

    def _on_rotate_reply(self, future, j: int, generation: int) -> None:
        if generation != self._generation or future is not self._rotation_call:
            return
        self._rotation_call = None
        reply = future.result()
        plan = self.session.plan
        if reply is not None and reply.success:
            if plan.state[j] == 'requested':
                plan.state[j] = 'commanded'
            self.get_logger().info(f'turntable: {reply.message}')
            return
        self._rotation_failed(j, reply.message if reply is not None else 'no reply')

    def _rotation_failed(self, j: int, why: str) -> None:
        plan = self.session.plan
        if plan.failed(self.session.estimator.elapsed):
            self.get_logger().warning(f'turntable refused rotation {j + 1} {plan.attempts} times (last: '
                                      f'{why}): turn the vehicle {self.input.rotation_angle_deg:g} deg '
                                      'about the vertical '
                                      'now; the turn is found from the gyros')
            self._publish_diagnostics()
        else:
            self.get_logger().warning(f'turntable refused rotation {j + 1} ({why}); trying again in '
                                      f'{self.input.rotation_retry_s:g} s')

    # ------------------------------------------------------------------ output
    def _publish(self, e: Estimate) -> None:
        self._heading_pub.publish(heading_msg(e, self.options.frame_id, self._heading_out))
        self._deg_out.data = heading_deg(e.heading)
        self._heading_deg_pub.publish(self._deg_out)
        d = self._drift_out
        sec, nanosec = divmod(int(e.stamp_ns), 1_000_000_000)
        d.header.stamp = TimeMsg(sec=sec, nanosec=nanosec)
        d.vector.x, d.vector.y, d.vector.z = (float(v) for v in e.gyro_bias)
        self._drift_pub.publish(d)
        self.published[HEADING_TOPIC] += 1
        self.published[HEADING_DEG_TOPIC] += 1
        self.published[DRIFT_TOPIC] += 1

    def diagnostic_status(self) -> DiagnosticStatus:
        level, message, values = self.session.status(self._stale)
        values['imu_topic'] = self.imu_topic
        values['batches'] = str(self.batches)
        return DiagnosticStatus(level=bytes([level]), name=ALIGNMENT_STATUS, message=message,
                                hardware_id=self.get_fully_qualified_name(),
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_diagnostics(self) -> None:
        status = self.diagnostic_status()
        self._level = (status.level, self.session.result, self.session.phase)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(msg)
        self.published[DIAGNOSTICS_TOPIC] += 1
        self._last_diag_wall = self._wall_s()

    def _report_if_changed(self) -> None:
        s = self.session
        level = self.session.status(self._stale)[0]
        if self._level is None or (bytes([level]), s.result, s.phase) != self._level:
            if self._level is not None and s.result == 'aligned' and self._level[1] != 'aligned':
                e = s.estimate
                self.get_logger().info(
                    f'aligned at t = {s.last_stamp_s:.1f} s (after {s.estimator.time_aligned:.1f} s): '
                    f'heading '
                    f'{heading_deg(e.heading):.3f} deg, sigma {math.degrees(e.sigma):.3f} deg, roll '
                    f'{math.degrees(e.roll):.3f} deg, pitch {math.degrees(e.pitch):.3f} deg')
            self._publish_diagnostics()

    def _check_stale(self) -> bool:
        quiet = self._wall_s() - self._alive_wall
        stale = [self.imu_topic] if quiet > self.options.stale_wall_timeout_s else []
        if stale == self._stale:
            return False
        if stale and self.session.aligned:
            self.get_logger().warning(f'{self.imu_topic} stopped: no usable message for '
                                      f'{self.options.stale_wall_timeout_s:g} s (wall)')
        elif stale:
            self.get_logger().error(f'{self.imu_topic} is stale: no usable message for '
                                    f'{self.options.stale_wall_timeout_s:g} s (wall)')
        else:
            self.get_logger().info(f'{self.imu_topic} is back')
        self._stale = stale
        return True

    def _on_diag_timer(self) -> None:
        self._check_stale()
        self._publish_diagnostics()

    def _on_wall_timer(self) -> None:
        changed = self._check_stale()
        if changed or self._wall_s() - self._last_diag_wall >= WALL_TICK_S:
            self._publish_diagnostics()

    # ------------------------------------------------------------------ restart
    def restart(self, reason: str) -> None:
        params = read_schema(self, StrapdownAlignmentParams)
        inputs = read_schema(self, ImuInputParams)
        if params != self.params or inputs != self.input:
            self.params, self.input = params, inputs
            self.session = StrapdownSession(params, inputs)
        else:
            self.session.restart(reason)
            self.session.events.clear()
        self._generation += 1
        self._rotation_call = None
        self._alive_wall = self._wall_s()
        self.get_logger().warning(f'alignment restarted ({reason}); waiting for samples')
        self._publish_diagnostics()

    def _on_clock_jump(self, jump) -> None:
        self.restart(f'/clock jumped back {-jump.delta.nanoseconds * 1e-9:.1f} s')
        # the stamps start again: a new gate (the old one would take them for out of order)
        self.session = StrapdownSession(self.params, self.input)

    def _on_restart(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.restart('alignment/restart called')
        response.success = True
        response.message = f'strapdown alignment by {self.params.method} restarted; waiting for samples'
        return response

    def _on_parameters_set(self, parameters) -> None:
        """Node options apply at once; the estimator's and the input's at the next restart."""
        apply_parameters_set(self, parameters, StrapdownNodeParams,
                             (StrapdownAlignmentParams, ImuInputParams), self._set_options)

    def _set_options(self, options: StrapdownNodeParams) -> None:
        self.options = options
        self._diag_timer = retimed(self, self._diag_timer, options.diagnostics_period_s, self._on_diag_timer)


def warm_up_session(ap: StrapdownAlignmentParams) -> float:
    """Compile (or load from numba's cache) the kernels the session runs, before a subscription
    exists: a throw-away session over 12 s of the model's noiseless readings (coarse, fine, a
    filter step, the update).  Returns the wall time it took [s]."""
    import dataclasses
    import time

    import numpy as np

    from gyrocompass_ros.core.strapdown.model import StrapdownModel
    from gyrocompass_ros.core.strapdown.params import StrapdownParams
    from gyrocompass_ros.core.strapdown.wire import encode_imu

    start = time.perf_counter()
    rate = 100.0
    p = StrapdownParams(latitude_deg=ap.latitude_deg, sample_rate_hz=rate, rotation_count=0)
    a = dataclasses.replace(ap, sample_rate_hz=rate, coarse_time_s=5.0, filter_step_s=1.0)
    model = StrapdownModel(p, errors=False)
    blk = model.block(int(12 * rate))
    session = StrapdownSession(a, ImuInputParams(input='imu', imu_frame_id='imu_link'))
    session.offer(decode_imu(encode_imu(np.round(blk.t * 1e9).astype(np.int64), 'imu_link', blk.gyro[0],
                                        blk.accel[0])))
    return time.perf_counter() - start


def is_imu_input(args=None) -> bool:
    """Whether ``alignment`` was started with ``input`` = ``imu``: from ``-p input:=imu`` or a
    params file (the node's section or ``/**``) among the ROS arguments."""
    import yaml

    argv = sys.argv if args is None else list(args)
    value = None
    for before, token in zip(argv, argv[1:]):
        if before in ('-p', '--param') and token.startswith('input:='):
            value = token.split(':=', 1)[1].strip().strip('"\'')
        elif before == '--params-file':
            try:
                with open(token) as f:
                    doc = yaml.safe_load(f) or {}
            except (OSError, yaml.YAMLError):
                continue                                   # rcl reports the file itself
            for section, body in doc.items() if isinstance(doc, dict) else ():
                name = str(section).rsplit('/', 1)[-1]
                if name in ('**', NODE_NAME) and isinstance(body, dict):
                    v = (body.get('ros__parameters') or {}).get('input')
                    if v is not None and value is None:
                        value = str(v)
    return value == 'imu'


class AlignmentWithInput:
    """What ``alignment``'s ``main()`` runs: the platform node, or with ``input:=imu`` the strapdown
    one.  ``run_node`` reads ``USAGE`` and ``SCHEMAS`` (the ``--help`` lists both inputs')
    and calls it to build the node."""

    def __init__(self, platform_class, args=None):
        self.platform_class = platform_class
        self.args = args
        self.USAGE = (platform_class.USAGE + '\n\nWith input:=imu, a strapdown IMU instead:\n'
                      + StrapdownAlignmentNode.USAGE)
        self.SCHEMAS = (ImuInputParams, *platform_class.SCHEMAS, *StrapdownAlignmentNode.SCHEMAS[:1],
                        StrapdownNodeParams)

    def __call__(self, **kwargs):
        if is_imu_input(self.args):
            return StrapdownAlignmentNode(**kwargs)
        return self.platform_class(**kwargs)


def main(args=None) -> int:
    """The strapdown alignment alone (``python -m gyrocompass_ros.nodes.strapdown_alignment``);
    ``alignment`` runs it with ``input:=imu``."""
    from gyrocompass_ros.nodes.lifecycle import run_node
    return run_node(StrapdownAlignmentNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
