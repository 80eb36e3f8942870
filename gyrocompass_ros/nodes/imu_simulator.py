"""ROS 2 node ``imu_simulator``: a parked strapdown IMU (DESIGN.md §8) on the ROS graph.

Runs :class:`~gyrocompass_ros.core.strapdown.model.StrapdownModel` (one run, the model the
offline tools and the Monte Carlo study run) paced against the wall clock at
``real_time_factor`` and publishes, stamped with simulation time:

- ``imu/data_raw`` (sensor_msgs/Imu, REP-145): rates [rad/s] and specific force [m/s^2] in
  ``frame_id`` (``imu_link``), every sample; no orientation (``orientation_covariance[0] = -1``);
  the covariance fields from the grade (``covariance: grade``: the white noise of one sample,
  ARW^2 * rate and VRW^2 * rate on the diagonals), or all zero / -1 as some drivers do;
- ``/clock`` every ``clock_period_s`` of simulation time (and before the first sample);
- ``sim/truth/heading`` (sensor_msgs/Imu, REP-103, the vehicle heading) every ``truth_period_s``.

Service ``turntable/rotate`` (std_srvs/Trigger), like ``platform/index``: with ``turntable``
true the model's scheduled rotations are off and each call starts one rotation about the
vertical (``rotation_angle_deg`` at ``rotation_rate_deg_s``, every other one back); refused
while rotating.  With ``turntable`` false the schedule of ``rotation_*`` runs (the vehicle
turned on the spot) and there is no such service.  ``sim/reset`` restarts at t = 0.

The messages are serialized a block at a time (:func:`~gyrocompass_ros.core.strapdown.wire.encode_imu`)
and published as bytes: at 200 Hz and 50x that is 10,000 messages a second.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from collections import Counter

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu
from std_srvs.srv import Trigger

from gyrocompass_ros.contract import (CLOCK_TOPIC, IMU_TOPIC, RESET_SERVICE,
                                      TRUTH_HEADING_TOPIC, TURNTABLE_SERVICE)
from gyrocompass_ros.core.schema import ParameterError
from gyrocompass_ros.core.strapdown.model import StrapdownModel
from gyrocompass_ros.core.strapdown.params import StrapdownParams, sensor_si
from gyrocompass_ros.core.strapdown.wire import encode_imu
from gyrocompass_ros.nodes.platform_simulator import Pacer, StartGate, truth_heading_msg
from gyrocompass_ros.nodes.qos import sensor_qos
from gyrocompass_ros.nodes.lifecycle import guard_clock, run_node
from gyrocompass_ros.nodes.options import COVARIANCES, ImuSimulatorNodeParams  # noqa: F401 (COVARIANCES: its users')
from gyrocompass_ros.nodes.ros_params import declare_schema, read_schema

NODE_NAME = 'imu_simulator'
TICK_S = 0.01                   # wall period of the pacing timer
MAX_BLOCK = 2000                # samples made and published per step of a tick
LOG_PERIOD_S = 30.0




def imu_covariances(p: StrapdownParams, kind: str):
    """``(gyro_cov, accel_cov)`` (3x3 each) of the messages: the grade's per-sample white noise
    (``N^2 * rate``, in (rad/s)^2 and (m/s^2)^2) on the diagonal, all zero, or -1 first."""
    if kind == 'zeros':
        return np.zeros((3, 3)), np.zeros((3, 3))
    if kind == 'none':
        no = np.zeros((3, 3))
        no[0, 0] = -1.0
        return no, no
    s = sensor_si(p)
    rate = p.sample_rate_hz
    return (np.eye(3) * max(s['arw'] ** 2 * rate, 1e-18), np.eye(3) * max(s['vrw'] ** 2 * rate, 1e-18))


class ImuSimulator(Node):
    """The simulated parked IMU as a ROS 2 node; keyword arguments go to ``Node``."""

    SCHEMAS = (StrapdownParams, ImuSimulatorNodeParams)
    USAGE = """A parked strapdown IMU (the strapdown model), paced at real_time_factor and
stamped with simulation time.  Publishes imu/data_raw (sensor_msgs/Imu, REP-145),
/clock and sim/truth/heading; services turntable/rotate (a rotation about the
vertical, with turntable:=true) and sim/reset."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.physics = declare_schema(self, StrapdownParams)
        self.options = declare_schema(self, ImuSimulatorNodeParams)
        if self.physics.imu_output != 'rate':
            raise ParameterError('imu_output', self.physics.imu_output,
                                 "sensor_msgs/Imu carries rates: imu_output must be 'rate'")
        self.model = self._make_model()
        self.model.block(2)                    # the kernels compiled or loaded before a publisher exists
        self.model = self._make_model()
        o = self.options
        qos = sensor_qos(o.qos_depth)
        self._gate = StartGate(self, IMU_TOPIC, o.wait_for_subscribers, o.wait_settle_s)
        self._clock_pub = self._gate.publisher(ClockMsg, CLOCK_TOPIC, qos) if o.publish_clock else None
        self._imu_pub = self._gate.publisher(Imu, IMU_TOPIC, qos)
        self._truth_pub = self._gate.publisher(Imu, TRUTH_HEADING_TOPIC, qos)
        if o.turntable:                         # a vehicle turned by hand has no such service
            self.create_service(Trigger, TURNTABLE_SERVICE, self._on_rotate)
        self.create_service(Trigger, RESET_SERVICE, self._on_reset)
        self.published: Counter[str] = Counter()
        self._gyro_cov, self._accel_cov = imu_covariances(self.physics, o.covariance)
        self._clock_msg = ClockMsg()
        self._truth_msg = truth_heading_msg(Time().to_msg(), 0.0)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._pacer = Pacer(o.real_time_factor, self._wall_s())
        self._restart_state()
        self._last_log = self._pacer.wall0
        self.create_timer(TICK_S, self._tick, clock=self._wall)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.clock_guard = guard_clock(self)
        self.get_logger().info(
            f'IMU at latitude {self.physics.latitude_deg} deg, heading '
            f'{self.physics.vehicle_heading_deg} deg, '
            f'{self.physics.sample_rate_hz:g} Hz, real-time factor {o.real_time_factor}, '
            + ('turntable on turntable/rotate' if o.turntable else
               f'{self.physics.rotation_count} scheduled rotation(s)')
            + (f', waiting for {o.wait_for_subscribers} subscriber(s)' if o.wait_for_subscribers else ''))

    def _make_model(self) -> StrapdownModel:
        p = self.physics
        if self.options.turntable:
            p = dataclasses.replace(p, rotation_count=0)
        return StrapdownModel(p)

    def _restart_state(self) -> None:
        self._last_t: float | None = None
        self._next_clock_ns = 0
        self._next_truth_ns = 0
        self._finished_wall = math.nan

    # ------------------------------------------------------------------ state
    @property
    def t(self) -> float:
        """Simulation time of the next sample [s]."""
        return self.model.k * self.model.h

    @property
    def finished(self) -> bool:
        d = self.options.duration_s
        return d > 0 and self._last_t is not None and self._last_t > d - self.model.h / 2

    def achieved_real_time_factor(self) -> float:
        wall = self._finished_wall if self.finished else self._wall_s()
        return self._pacer.achieved(wall, self.t)

    def _wall_s(self) -> float:
        return self._wall.now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ pacing
    def _tick(self) -> None:
        """Make and publish every sample that is due, a block at a time; never longer than a tick."""
        now = self._wall_s()
        if not self._gate.started:
            if not self._gate.open(now):
                return
            self._pacer.anchor(self.options.real_time_factor, now, self.t)
        due = self._pacer.due(now)
        h = self.model.h
        while not self.finished and self.t <= due and self._wall_s() - now < TICK_S:
            n = min(MAX_BLOCK, int((due - self.t) / h) + 1)
            if self.options.duration_s > 0:
                n = min(n, int(round((self.options.duration_s - self.t) / h)) + 1)
            if n <= 0:
                break
            self._publish(self.model.block(n))
            if self.finished:
                self._finished_wall = self._wall_s()
                self._log_rate(f'reached duration_s = {self.options.duration_s} s')
                break
        if now - self._last_log >= LOG_PERIOD_S and not self.finished:
            self._log_rate('running')

    def _log_rate(self, what: str) -> None:
        self._last_log = self._wall_s()
        achieved = self.achieved_real_time_factor()
        line = (f'{what}: t = {self.t:.1f} s, real-time factor {achieved:.1f} (requested '
                f'{self._pacer.factor:g}')
        if achieved < 0.9 * self._pacer.factor:
            self.get_logger().warning(line + ', cannot keep up)')
        else:
            self.get_logger().info(line + ')')

    def _publish(self, blk) -> None:
        """One block: /clock (when due) before the sample it stamps, the IMU messages, the truth.

        Which samples a /clock or a truth message goes with is found for the whole block at once
        (the first sample of each new period); between two of them the IMU messages, already
        serialized, go out in one tight loop of ``publish_raw`` under one hold of the handle (what
        ``Publisher.publish(bytes)`` does per call)."""
        stamps = np.round(blk.t * 1e9).astype(np.int64)
        data = encode_imu(stamps, self.options.imu_frame_id, blk.gyro[0], blk.accel[0], self._gyro_cov,
                          self._accel_cov)
        clock_ns = int(round(self.options.clock_period_s * 1e9))
        truth_ns = int(round(self.options.truth_period_s * 1e9))
        clock_at = (_period_starts(stamps, self._next_clock_ns, clock_ns) if self._clock_pub is not None
                    else np.empty(0, np.intp))
        truth_at = _period_starts(stamps, self._next_truth_ns, truth_ns)
        if clock_at.size:
            self._next_clock_ns = (int(stamps[clock_at[-1]]) // clock_ns + 1) * clock_ns
        if truth_at.size:
            self._next_truth_ns = (int(stamps[truth_at[-1]]) // truth_ns + 1) * truth_ns
        heading = blk.truth_heading[0]
        clock, truth, imu = self._clock_pub, self._truth_pub, self._imu_pub.handle
        # the samples where something else goes out: /clock before the IMU message, the truth after
        clock_set, truth_set = set(clock_at.tolist()), set(truth_at.tolist())
        start = 0
        for k in sorted(clock_set | {j + 1 for j in truth_set} | {len(data)}):
            with imu:
                raw = imu.publish_raw
                for d in data[start:k]:
                    raw(d)
            start = k
            if k - 1 in truth_set:
                stamp = int(stamps[k - 1])
                truth.publish(truth_heading_msg(_time(stamp), float(heading[k - 1]), self._truth_msg))
            if k in clock_set:
                self._clock_msg.clock = _time(int(stamps[k]))
                clock.publish(self._clock_msg)
        self._last_t = float(blk.t[-1])
        self.published[IMU_TOPIC] += len(stamps)
        self.published[CLOCK_TOPIC] += len(clock_at)
        self.published[TRUTH_HEADING_TOPIC] += len(truth_at)

    # ------------------------------------------------------------------ parameters, services
    def _on_parameters_set(self, parameters) -> None:
        if any(p.name in ImuSimulatorNodeParams.field_map() for p in parameters):
            self.options = read_schema(self, ImuSimulatorNodeParams)
            self._pacer.anchor(self.options.real_time_factor, self._wall_s(), self.t)
        physics = [p for p in parameters if p.name in StrapdownParams.field_map()]
        if physics:
            self.get_logger().info(', '.join(f'{p.name} = {p.value}' for p in physics)
                                   + ' take effect at the next sim/reset')

    def _on_rotate(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Start a rotation about the vertical (refused without a turntable, while rotating, when
        finished)."""
        p = self.physics
        if not self.options.turntable:
            response.success = False
            response.message = 'no turntable (turntable:=false): the rotation schedule runs'
        elif self.finished:
            response.success = False
            response.message = f'simulation finished at duration_s = {self.options.duration_s} s'
        elif not self.model.command_rotation():
            response.success = False
            response.message = f'still rotating at t = {self.t:.2f} s; rotate after it'
        else:
            response.success = True
            response.message = (f'rotating {p.rotation_angle_deg:g} deg about the vertical at t = '
                                f'{self.t:.2f} s '
                                f'(peak {p.rotation_rate_deg_s:g} deg/s, {p.rotation_duration_s:.1f} s)')
        self.get_logger().info(f'turntable/rotate: {response.message}')
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.physics = read_schema(self, StrapdownParams)
        self.model = self._make_model()
        self._gyro_cov, self._accel_cov = imu_covariances(self.physics, self.options.covariance)
        self._restart_state()
        self._pacer.anchor(self.options.real_time_factor, self._wall_s(), 0.0)
        response.success = True
        response.message = 'restarted at t = 0 with the current parameters'
        self.get_logger().info(f'sim/reset: {response.message}')
        return response


def _period_starts(stamps: np.ndarray, next_ns: int, period_ns: int) -> np.ndarray:
    """Indices of the samples that begin a new period of ``period_ns`` (the first at or after
    ``next_ns``, then the first of each later period): where a /clock or truth message is due."""
    if stamps.size == 0:
        return np.empty(0, np.intp)
    period = stamps // period_ns
    new = np.empty(stamps.size, bool)
    new[0] = stamps[0] >= next_ns
    new[1:] = (period[1:] != period[:-1]) & (stamps[1:] >= next_ns)
    return np.flatnonzero(new)


def _time(stamp_ns: int):
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    msg = Time().to_msg()
    msg.sec, msg.nanosec = sec, nanosec
    return msg


def main(args=None) -> int:
    """Run the node; a refused start-up parameter is one error line and exit status 1.

    Fast DDS publishes synchronously here unless ``RMW_FASTRTPS_PUBLICATION_MODE`` says otherwise
    (Jazzy's rmw default is asynchronous): to two reliable readers over shared memory a synchronous
    publish cost this 2-core machine 15-45 us of CPU a message, an asynchronous one 80-160 us (its
    sending thread's hand-over included; ``bench/bench_strapdown_node.py``), and the IMU sends
    10,000 or more a second.
    """
    import os
    os.environ.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', 'SYNCHRONOUS')
    return run_node(ImuSimulator, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
