"""ROS 2 node ``platform_simulator``: the simulated gimballed platform (DESIGN.md §4).

Runs :class:`~gyrocompass_ros.core.platform.PlatformModel` (one run) paced against the
wall clock at ``real_time_factor`` and publishes every step, stamped with simulation
time: ``/clock``, ``platform/tilt``, ``platform/integrator_velocity``,
``platform/gimbal``, ``sim/truth/heading`` and ``sim/truth/gyro_drift``.  Services
``platform/index`` (start a 180 deg turn) and ``sim/reset`` (restart from t = 0 with
the current parameters).

Parameters are every field of :class:`~gyrocompass_ros.core.params.PlatformParams`
(validated when set, applied at the next ``sim/reset``) and of
:class:`SimulatorNodeParams` (applied at once).
"""
from __future__ import annotations

import math
import sys
from collections import Counter

from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from gyrocompass_ros.contract import (CLOCK_TOPIC, GIMBAL_JOINT, GIMBAL_TOPIC, INDEX_SERVICE,
                                      PLATFORM_FRAME, RESET_SERVICE,
                                      TILT_TOPIC, TRUTH_DRIFT_TOPIC, TRUTH_HEADING_TOPIC,
                                      VEHICLE_FRAME, VELOCITY_TOPIC)
from gyrocompass_ros.core.params import PlatformParams
from gyrocompass_ros.core.platform import PlatformModel, Sample
from gyrocompass_ros.core.rep103 import heading_to_quaternion
from gyrocompass_ros.core.warmup import warm_up_platform
from gyrocompass_ros.nodes.lifecycle import guard_clock, run_node
from gyrocompass_ros.nodes.options import NODE_SCHEMAS, SimulatorNodeParams
from gyrocompass_ros.nodes.qos import sensor_qos
from gyrocompass_ros.nodes.ros_params import declare_schema, read_schema

NODE_NAME = 'platform_simulator'
TRUTH_VARIANCE = 1e-12          # rad^2 on the truth orientation (it is exact)
TICK_S = 0.01                   # wall period of the pacing timer
LOG_PERIOD_S = 30.0             # wall period of the real-time-factor log line


class Pacer:
    """Maps wall time to the simulation time that is due: ``sim0 + (wall - wall0) * factor``.

    Re-anchored whenever the factor changes or the simulation restarts, so neither
    causes a jump or a burst of catch-up steps.
    """

    def __init__(self, factor: float, wall: float, sim: float = 0.0):
        self.anchor(factor, wall, sim)

    def anchor(self, factor: float, wall: float, sim: float) -> None:
        self.factor, self.wall0, self.sim0 = factor, wall, sim

    def due(self, wall: float) -> float:
        """Simulation time that should have been reached at wall time ``wall``."""
        return self.sim0 + (wall - self.wall0) * self.factor

    def achieved(self, wall: float, sim: float) -> float:
        """Real-time factor achieved since the anchor (nan before any wall time passed)."""
        elapsed = wall - self.wall0
        return (sim - self.sim0) / elapsed if elapsed > 0 else math.nan


class StartGate:
    """Holds a simulator at t = 0 until its subscribers are there (``wait_for_subscribers``).

    With ``wait`` > 0 it opens once ``wait`` subscriptions are DDS-matched on ``main_topic`` and,
    on every topic published through :meth:`publisher`, every subscription the graph shows is
    matched (so a recorder that subscribed to all topics gets the first message of each, not only
    of the main topic), all of it for ``settle_s`` of wall time running (a subscriber creates its
    subscriptions one by one); with ``wait`` 0 at once.  ``matched``: the DDS-matched
    subscriptions per published topic, kept by the publishers' matched events.
    """

    def __init__(self, node: Node, main_topic: str, wait: int, settle_s: float):
        self.node, self.main_topic, self.wait, self.settle_s = node, main_topic, wait, settle_s
        self.matched: dict[str, int] = {}
        self.publishers: dict[str, object] = {}
        self.started = False
        self._all_matched_since: float | None = None

    def publisher(self, msg_type, topic: str, qos):
        """A publisher on ``node`` whose DDS-matched subscription count is kept in ``matched``."""
        def on_matched(info, topic=topic):
            self.matched[topic] = info.current_count
        self.matched[topic] = 0
        pub = self.node.create_publisher(msg_type, topic, qos,
                                         event_callbacks=PublisherEventCallbacks(matched=on_matched))
        self.publishers[topic] = pub
        return pub

    def subscribers_ready(self) -> bool:
        """``wait`` matched on the main topic, and every subscription the graph shows on each
        published topic matched."""
        if self.matched[self.main_topic] < self.wait:
            return False
        return all(self.matched[t] >= pub.get_subscription_count() for t, pub in self.publishers.items())

    def open(self, now: float) -> bool:
        """Whether the simulation may run at wall time ``now`` [s]; the tick it first says so is
        t = 0 (``started``), logged with the counts when it waited."""
        if self.started:
            return True
        if self.wait:
            if not self.subscribers_ready():
                self._all_matched_since = None
                return False
            if self._all_matched_since is None:
                self._all_matched_since = now
            if now - self._all_matched_since < self.settle_s:
                return False
            self.node.get_logger().info('subscribers matched: ' + ', '.join(
                f'{t} {n}' for t, n in self.matched.items()))
        self.started = True
        return True


def _vector3(stamp, frame: str, x: float, y: float, z: float) -> Vector3Stamped:
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    return _fill_vector3(msg, stamp, x, y, z)


def _fill_vector3(msg: Vector3Stamped, stamp, x: float, y: float, z: float) -> Vector3Stamped:
    msg.header.stamp = stamp
    v = msg.vector
    v.x, v.y, v.z = float(x), float(y), float(z)
    return msg


def truth_heading_msg(stamp, heading: float, msg: Imu | None = None) -> Imu:
    """``sensor_msgs/Imu`` of a true heading [rad, clockwise from north] (REP-103 ENU);
    ``msg``, one an earlier call returned, is filled again instead of a new one."""
    if msg is None:
        msg = Imu()
        msg.header.frame_id = VEHICLE_FRAME
        msg.orientation_covariance[0::4] = [TRUTH_VARIANCE] * 3
        msg.angular_velocity_covariance[0] = -1.0
        msg.linear_acceleration_covariance[0] = -1.0
    msg.header.stamp = stamp
    o = msg.orientation
    o.x, o.y, o.z, o.w = heading_to_quaternion(heading).tolist()
    return msg


class _Messages:
    """The simulator's six messages of one step, made once and filled again at every step
    (publishing copies a message, so one of each serves the whole run)."""

    def __init__(self):
        self.clock = ClockMsg()
        self.tilt = _vector3(Time().to_msg(), PLATFORM_FRAME, 0.0, 0.0, 0.0)
        self.velocity = _vector3(Time().to_msg(), PLATFORM_FRAME, 0.0, 0.0, 0.0)
        self.drift = _vector3(Time().to_msg(), PLATFORM_FRAME, 0.0, 0.0, 0.0)
        self.gimbal = JointState(name=[GIMBAL_JOINT], position=[0.0], velocity=[0.0])
        self.heading = truth_heading_msg(Time().to_msg(), 0.0)


class PlatformSimulator(Node):
    """The simulated platform as a ROS 2 node; keyword arguments go to ``Node``.

    Raises
    ------
    ParameterError
        A start-up parameter value is refused; the message names the parameter.
    """

    SCHEMAS = NODE_SCHEMAS[NODE_NAME]
    USAGE = """The simulated gimballed inertial platform (paper eq. 1), paced at
real_time_factor and stamped with simulation time.  Publishes /clock,
platform/tilt, platform/integrator_velocity, platform/gimbal, sim/truth/heading,
sim/truth/gyro_drift; services platform/index (180 deg turn) and sim/reset.
Physics parameters set at runtime take effect at the next sim/reset, node options
at once."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.physics = declare_schema(self, PlatformParams)
        self.options = declare_schema(self, SimulatorNodeParams)
        # the model's kernels compiled (or loaded from numba's cache) before the first
        # publisher exists, so t = 0 is not late by a compilation
        self.warm_up = warm_up_platform(self.physics)
        self.get_logger().debug(f'platform kernels ready in {self.warm_up}')

        qos = sensor_qos(self.options.qos_depth)
        self._gate = StartGate(self, VELOCITY_TOPIC, self.options.wait_for_subscribers,
                               self.options.wait_settle_s)
        self._matched = self._gate.matched      # DDS-matched subscriptions per publisher
        self._clock_pub = (self._gate.publisher(ClockMsg, CLOCK_TOPIC, qos)
                           if self.options.publish_clock else None)
        self._tilt_pub = self._gate.publisher(Vector3Stamped, TILT_TOPIC, qos)
        self._velocity_pub = self._gate.publisher(Vector3Stamped, VELOCITY_TOPIC, qos)
        self._gimbal_pub = self._gate.publisher(JointState, GIMBAL_TOPIC, qos)
        self._heading_pub = self._gate.publisher(Imu, TRUTH_HEADING_TOPIC, qos)
        self._drift_pub = self._gate.publisher(Vector3Stamped, TRUTH_DRIFT_TOPIC, qos)
        self._reported_matched: dict[str, int] | None = None   # as last logged, once started
        self.create_service(Trigger, INDEX_SERVICE, self._on_index)
        self.create_service(Trigger, RESET_SERVICE, self._on_reset)

        self.published: Counter[str] = Counter()
        self._out = _Messages()
        self.model = PlatformModel(self.physics)
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._pacer = Pacer(self.options.real_time_factor, self._wall_s())
        self._last_t: float | None = None   # stamp of the last published sample
        self._finished_wall = math.nan       # wall time at which duration_s was reached
        self._last_log = self._pacer.wall0
        self.create_timer(TICK_S, self._tick, clock=self._wall)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.clock_guard = guard_clock(self)    # with use_sim_time (a /** file sets it for all)
        self.get_logger().info(
            f'platform at latitude {self.physics.latitude_deg} deg, heading '
            f'{self.physics.vehicle_heading_deg} deg, step {self.model.h} s, real-time factor '
            f'{self.options.real_time_factor}'
            + (f', waiting for {self.options.wait_for_subscribers} subscriber(s)'
               if self.options.wait_for_subscribers else ''))

    # ------------------------------------------------------------------ state
    @property
    def t(self) -> float:
        """Simulation time of the next sample to publish [s]."""
        return self.model.t

    @property
    def finished(self) -> bool:
        """True once the sample at ``duration_s`` (if non-zero) has been published."""
        duration = self.options.duration_s
        return (duration > 0 and self._last_t is not None
                and self._last_t > duration - self.model.h / 2)

    def achieved_real_time_factor(self) -> float:
        """Real-time factor achieved since the last start, reset or factor change
        (until ``duration_s`` was reached)."""
        wall = self._finished_wall if self.finished else self._wall_s()
        return self._pacer.achieved(wall, self.model.t)

    def _wall_s(self) -> float:
        return self._wall.now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ pacing
    def _tick(self) -> None:
        """Step and publish every sample that is due; never work longer than one tick."""
        now = self._wall_s()
        if not self._gate.started:
            if not self._gate.open(now):
                return
            self._reported_matched = dict(self._matched)
            self._pacer.anchor(self.options.real_time_factor, now, self.model.t)
        self._report_subscribers()
        due = self._pacer.due(now)
        while not self.finished and self.model.t <= due and self._wall_s() - now < TICK_S:
            self._publish(self.model.sample())
            if self.finished:
                self._finished_wall = self._wall_s()
                self._log_rate(f'reached duration_s = {self.options.duration_s} s')
                break
            self.model.step()
        if now - self._last_log >= LOG_PERIOD_S and not self.finished:
            self._log_rate('running')

    def _report_subscribers(self) -> None:
        """One line when the DDS-matched subscriptions change after the start: a warning
        when a topic has lost its last subscriber (a peer gone), an info line otherwise (one
        back, one more); the simulator publishes on either way."""
        if self._reported_matched is None or self._matched == self._reported_matched:
            return
        before, self._reported_matched = self._reported_matched, dict(self._matched)
        counts = ', '.join(f'{t} {n}' for t, n in self._reported_matched.items())
        gone = [t for t, n in self._reported_matched.items() if n == 0 and before.get(t, 0) > 0]
        if gone:
            self.get_logger().warning(f'no subscriber left on {", ".join(gone)} at t = '
                                      f'{self.model.t:.1f} s; publishing on (subscribers: {counts})')
        else:
            self.get_logger().info(f'subscribers changed at t = {self.model.t:.1f} s: {counts}')

    def _log_rate(self, what: str) -> None:
        """Log the achieved real-time factor; a warning if it falls short of the request."""
        self._last_log = self._wall_s()
        achieved = self.achieved_real_time_factor()
        line = (f'{what}: t = {self.model.t:.1f} s, real-time factor {achieved:.1f} (requested '
                f'{self._pacer.factor:g}')
        # one call site per severity: rclpy raises ValueError when one call site logs at
        # two severities (a run that falls short after keeping up, issue 18)
        if achieved < 0.9 * self._pacer.factor:
            self.get_logger().warning(line + ', cannot keep up)')
        else:
            self.get_logger().info(line + ')')

    # ------------------------------------------------------------------ publishing
    def _publish(self, s: Sample) -> None:
        """Publish one sample; /clock first so its time is known before the readings."""
        stamp = Time(nanoseconds=round(s.t * 1e9)).to_msg()
        self._last_t = s.t
        m = self._out
        if self._clock_pub is not None:
            m.clock.clock = stamp
            self._clock_pub.publish(m.clock)
            self.published[CLOCK_TOPIC] += 1
        tilt, velocity = s.tilt[0].tolist(), s.velocity[0].tolist()
        self._send(self._tilt_pub, TILT_TOPIC, _fill_vector3(m.tilt, stamp, tilt[0], tilt[1], 0.0))
        self._send(self._velocity_pub, VELOCITY_TOPIC,
                   _fill_vector3(m.velocity, stamp, velocity[0], velocity[1], 0.0))
        m.gimbal.header.stamp = stamp
        m.gimbal.position[0] = float(s.gimbal_angle[0])
        m.gimbal.velocity[0] = float(s.gimbal_rate[0])
        self._send(self._gimbal_pub, GIMBAL_TOPIC, m.gimbal)
        self._send(self._heading_pub, TRUTH_HEADING_TOPIC,
                   truth_heading_msg(stamp, float(s.vehicle_heading[0]), m.heading))
        self._send(self._drift_pub, TRUTH_DRIFT_TOPIC, _fill_vector3(m.drift, stamp, *s.drift[0].tolist()))

    def _send(self, publisher, topic: str, msg) -> None:
        publisher.publish(msg)
        self.published[topic] += 1

    # ------------------------------------------------------------------ parameters
    def _on_parameters_set(self, parameters) -> None:
        """Apply node options at once; physics changes wait for ``sim/reset``."""
        node_fields = SimulatorNodeParams.field_map()
        if any(p.name in node_fields for p in parameters):
            self.options = read_schema(self, SimulatorNodeParams)
            self._pacer.anchor(self.options.real_time_factor, self._wall_s(), self.model.t)
        physics = [p for p in parameters if p.name in PlatformParams.field_map()]
        if physics:
            self.get_logger().info(
                ', '.join(f'{p.name} = {p.value}' for p in physics) + ' take effect at the next sim/reset')

    # ------------------------------------------------------------------ services
    def _on_index(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Start a 180 deg turn of the platform (refused while turning or when finished)."""
        if self.finished:
            response.success = False
            response.message = f'simulation finished at duration_s = {self.options.duration_s} s'
        elif self.model.turning()[0]:
            response.success = False
            response.message = f'platform is still turning at t = {self.model.t:.1f} s; index after the turn'
        else:
            self.model.command_index()
            slew = self.model.runs[0].slew_rate_deg_s
            response.success = True
            response.message = (f'turning to position {int(self.model.position[0])} at t = '
                                f'{self.model.t:.1f} s, 180 deg at {slew:g} deg/s ({180.0 / slew:.1f} s)')
        self.get_logger().info(f'platform/index: {response.message}')
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Rebuild the model from the current parameters and restart at t = 0."""
        self.physics = read_schema(self, PlatformParams)
        self.model = PlatformModel(self.physics)
        self._last_t = None
        self._pacer.anchor(self.options.real_time_factor, self._wall_s(), 0.0)
        response.success = True
        response.message = 'restarted at t = 0 with the current parameters'
        self.get_logger().info(f'sim/reset: {response.message}')
        return response


def main(args=None) -> int:
    """Run the node; a refused start-up parameter is one error line and exit status 1."""
    return run_node(PlatformSimulator, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
