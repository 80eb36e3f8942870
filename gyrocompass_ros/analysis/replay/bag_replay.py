"""Estimators over a recorded bag: read the sensor streams, replay them, keep a Trace.

The offline counterpart of the alignment node (no rclpy): :func:`read_streams` takes
``platform/tilt``, ``platform/integrator_velocity`` and ``platform/gimbal`` from a bag
and matches them by header stamp, exactly as the node does, with ``sim/truth/heading``
and ``sim/truth/gyro_drift`` at the same stamps when the bag has them;
:func:`run_over_samples` feeds the samples to an estimator of
:mod:`gyrocompass_ros.core.estimators` and returns the same
:class:`~gyrocompass_ros.core.procedure.Trace` that
:func:`~gyrocompass_ros.core.procedure.run_alignment` returns over the model, so the
tables and plots serve both.

A bag cannot be told to turn: the estimators follow the recorded gimbal.
:func:`bag_schedule` says how each method is run over a given bag's turn.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ...bag import BagError, BagReader
from ...contract import (DRIFT_TOPIC, GIMBAL_TOPIC, HEADING_TOPIC, TILT_TOPIC, TRUTH_DRIFT_TOPIC,
                        TRUTH_HEADING_TOPIC, VELOCITY_TOPIC, joint_values, stamp_ns)
from ...core.angles import wrap_pi
from ...core.estimators import Estimator, estimator_class, is_turning
from ...core.params import AlignmentParams
from ...core.procedure import Trace, drive
from ...core.readings import InputGate, Readings
from ...core.rep103 import quaternion_to_heading
from ...core.schema import ParameterError
from ...core.units import DEG

# role -> (topic name suffix, message type); topics match with or without a namespace
SENSORS = {
    'tilt': (TILT_TOPIC, 'geometry_msgs/msg/Vector3Stamped'),
    'velocity': (VELOCITY_TOPIC, 'geometry_msgs/msg/Vector3Stamped'),
    'gimbal': (GIMBAL_TOPIC, 'sensor_msgs/msg/JointState'),
}
# optional: the simulator's truth, and the alignment node's output of the live run
OPTIONAL = {
    'truth_heading': (TRUTH_HEADING_TOPIC, 'sensor_msgs/msg/Imu'),
    'truth_drift': (TRUTH_DRIFT_TOPIC, 'geometry_msgs/msg/Vector3Stamped'),
    'live_heading': (HEADING_TOPIC, 'sensor_msgs/msg/Imu'),
    'live_drift': (DRIFT_TOPIC, 'geometry_msgs/msg/Vector3Stamped'),
}
STEP_TOLERANCE = 0.01       # relative mismatch allowed between the bag's spacing and step_s


@dataclass
class BagStreams:
    """The alignment inputs of a bag: one row per sample whose three readings all exist.

    Attributes
    ----------
    path : Path
        The bag.
    topics : dict of str to str
        The topic used for each role: ``tilt``, ``velocity``, ``gimbal`` and, if
        present, ``truth_heading``, ``truth_drift``, ``live_heading``, ``live_drift``.
    stamp_ns : ndarray (N,) of int
        Header stamps of the samples, increasing.
    tilt, velocity : ndarray (N, 2)
        Accelerometer angles [rad] and integrator outputs [m/s].
    gimbal_angle, gimbal_rate : ndarray (N,)
        Angle-sensor reading [rad] and its rate [rad/s].
    truth_heading : ndarray (N,) or None
        True vehicle heading [rad, clockwise from north] (nan at a stamp it lacks).
    truth_drift : ndarray (N, 3) or None
        True gyro drifts, platform axes [rad/s].
    live_heading : ndarray (N, 2) or None
        What the alignment node published live at the sample's stamp: heading [rad]
        and its sigma (square root of the yaw variance) [rad]; nan where it published
        nothing.
    live_drift : ndarray (N, 2) or None
        The node's horizontal drift estimates [rad/s].
    unmatched : int
        Sensor messages whose stamp lacks one of the other two readings.
    ignored : int
        Messages after the first stamp that went backwards on their topic (a
        ``sim/reset`` or a looped recording: only the first run is analysed).
    rejected : int
        Sensor messages with a non-finite value and gimbal messages without the
        ``azimuth`` joint's angle and rate (left out, as the alignment node leaves them
        out).
    warnings : tuple of str
        Where the bag's ``metadata.yaml`` disagrees with its data files
        (:attr:`~gyrocompass_ros.bag.BagReader.warnings`).
    """

    path: Path
    topics: dict
    stamp_ns: np.ndarray
    tilt: np.ndarray
    velocity: np.ndarray
    gimbal_angle: np.ndarray
    gimbal_rate: np.ndarray
    truth_heading: np.ndarray | None
    truth_drift: np.ndarray | None
    live_heading: np.ndarray | None = None
    live_drift: np.ndarray | None = None
    unmatched: int = 0
    ignored: int = 0
    rejected: int = 0
    warnings: tuple = ()

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @property
    def t(self) -> np.ndarray:
        """Stamps in seconds, as the alignment node gives them to the estimator."""
        return self.stamp_ns * 1e-9

    @property
    def elapsed(self) -> np.ndarray:
        """Seconds since the first sample."""
        return self.t - self.t[0]

    def step_s(self) -> float:
        """The median spacing of the samples [s]."""
        return float(np.median(np.diff(self.t))) if len(self) > 1 else math.nan

    def head(self, n: int) -> BagStreams:
        """The first ``n`` samples."""
        cut = {f.name: getattr(self, f.name)[:n] for f in dataclasses.fields(self)
               if isinstance(getattr(self, f.name), np.ndarray)}
        return dataclasses.replace(self, **cut)


def find_topics(available: dict, namespace: str | None = None) -> dict:
    """The bag topic for each role, matched by name suffix (any namespace).

    Parameters
    ----------
    available : dict of str to str
        Topic name -> message type, as in the bag.
    namespace : str, optional
        Only topics in this namespace (``/robot1``).

    Returns
    -------
    dict of str to str
        Role -> topic; every sensor role, and the truth roles that are present.

    Raises
    ------
    BagError
        If a sensor topic is missing, a role matches several topics, or a topic has
        another message type.
    """
    prefix = '/' + namespace.strip('/') + '/' if namespace and namespace.strip('/') else '/'
    found, missing = {}, []
    for role, (suffix, msgtype) in {**SENSORS, **OPTIONAL}.items():
        names = [t for t in available if t.endswith('/' + suffix)
                 and (namespace is None or t == prefix + suffix)]
        if len(names) > 1:
            raise BagError(f"several topics end in '{suffix}' ({', '.join(sorted(names))}); "
                           'choose one namespace with --namespace')
        if not names:
            if role in SENSORS:
                missing.append(suffix)
            continue
        if available[names[0]] != msgtype:
            raise BagError(f'topic {names[0]} is {available[names[0]]}, expected {msgtype}')
        found[role] = names[0]
    if missing:
        where = f' in namespace {prefix.rstrip("/")}' if namespace else ''
        raise BagError(f"no {', '.join(missing)} topic{where}: the bag has "
                       f"{', '.join(sorted(available)) or 'no topics'}")
    return found


def _values(role: str, msg):
    """The numbers a role keeps of one decoded message (None if it has none).

    A gimbal message must carry the angle and rate of joint ``azimuth`` (or of its only,
    unnamed joint), as the alignment node requires.
    """
    if role in ('tilt', 'velocity'):
        return msg.vector.x, msg.vector.y
    if role == 'truth_drift':
        return msg.vector.x, msg.vector.y, msg.vector.z
    if role == 'live_drift':
        return msg.vector.x, msg.vector.y
    if role in ('truth_heading', 'live_heading'):
        q = msg.orientation
        heading = float(quaternion_to_heading((q.x, q.y, q.z, q.w)))
        return (heading,) if role == 'truth_heading' else (heading, math.sqrt(msg.orientation_covariance[8]))
    return joint_values(msg)


def read_streams(path, namespace: str | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 params: AlignmentParams | None = None) -> BagStreams:
    """Read the alignment inputs (and the truth, if recorded) from a bag.

    The sensor messages go, in the order they were recorded, through the same input
    gate as the alignment node's (:class:`~gyrocompass_ros.core.readings.InputGate`:
    checks, plausibility bounds from ``params``, frame, duplicates, order, matching by
    stamp), so a faulty bag gives the samples the node would have been fed.

    Parameters
    ----------
    path : str or Path
        Bag directory or ``.mcap`` file.
    namespace : str, optional
        Use the topics of this namespace (needed when the bag holds several).
    progress : callable, optional
        ``progress(messages_read, messages_total)``, called after every message.
    params : AlignmentParams, optional
        For the gate's plausibility bounds (the defaults otherwise).

    Returns
    -------
    BagStreams

    Raises
    ------
    BagError
        If the bag cannot be read, lacks a sensor topic or has no complete sample.
    """
    with BagReader(path) as reader:
        warnings = tuple(reader.warnings)
        try:
            topics = find_topics({t: m.msgtype for t, m in reader.topics.items()}, namespace)
        except BagError as exc:
            raise BagError(f'{path}: {exc}') from None
        role_of = {topic: role for role, topic in topics.items()}
        total = sum(reader.topics[t].message_count for t in role_of)
        rows = {role: {} for role in topics if role not in SENSORS}
        samples = {}
        gate = InputGate(params or AlignmentParams())
        last = dict.fromkeys(topics, -1)
        ended = set()                          # roles whose stamps went backwards once
        ignored = malformed = 0
        messages = reader.decoded_messages(role_of)
        for n, (topic, _, _, msg) in enumerate(messages, 1):
            role = role_of[topic]
            stamp = stamp_ns(msg.header.stamp)
            if role in ended or stamp < last[role] or (role not in SENSORS and stamp == last[role]):
                ended.add(role)                # the first run of this topic is over
                ignored += 1
            elif (values := _values(role, msg)) is None:
                malformed += role in SENSORS   # the alignment node rejects these too
            elif role in SENSORS:
                last[role] = max(last[role], stamp)
                for readings in gate.offer(role, stamp, msg.header.frame_id, values).samples:
                    samples[readings.stamp_ns] = readings
            elif np.all(np.isfinite(values)):
                rows[role][stamp] = values
                last[role] = stamp
            if progress is not None:
                progress(n, total)
    samples.update((r.stamp_ns, r) for r in gate.flush())     # the bag's end
    stamps = sorted(samples)
    if not stamps:
        raise BagError(f'{path}: no sample with tilt, velocity and gimbal at the same header stamp')
    unmatched = gate.unmatched + gate.pending
    rejected = sum(gate.rejected.values()) + malformed

    def column(role, width, fill=math.nan):
        table = rows[role]
        return np.array([table.get(s, (fill,) * width) for s in stamps], dtype=float)

    return BagStreams(
        path=Path(path), topics=topics, stamp_ns=np.array(stamps, dtype=np.int64),
        tilt=np.array([samples[s].tilt[0] for s in stamps]),
        velocity=np.array([samples[s].velocity[0] for s in stamps]),
        gimbal_angle=np.array([samples[s].gimbal_angle[0] for s in stamps]),
        gimbal_rate=np.array([samples[s].gimbal_rate[0] for s in stamps]),
        truth_heading=column('truth_heading', 1)[:, 0] if 'truth_heading' in rows else None,
        truth_drift=column('truth_drift', 3) if 'truth_drift' in rows else None,
        live_heading=column('live_heading', 2) if 'live_heading' in rows else None,
        live_drift=column('live_drift', 2) if 'live_drift' in rows else None,
        unmatched=unmatched, ignored=ignored, rejected=rejected, warnings=warnings)


# ---------------------------------------------------------------- the bag's turn
def turns(streams: BagStreams, p: AlignmentParams) -> list[tuple[int, int]]:
    """Index ranges ``(first, stop)`` of the samples taken while the platform turned.

    The estimators' own test: a sample's gimbal rate above half the slew rate means the
    platform turned during the step ending at it.  ``stop`` is the first sample at rest
    again (``len(streams)`` if the bag ends in the turn).
    """
    moving = is_turning(streams.gimbal_rate, p.slew_rate_deg_s)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], moving.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2])]


@dataclass(frozen=True)
class Schedule:
    """How a method runs over a bag.

    Attributes
    ----------
    params : AlignmentParams
        The parameters to build the estimator with.
    samples : int
        How many samples (from the start) to feed.
    note : str
        One line for the report ('' if the method runs as it would live).
    problem : str
        Why the method gives no estimate over this bag ('' if it does).
    """

    params: AlignmentParams
    samples: int
    note: str = ''
    problem: str = ''


def bag_schedule(p: AlignmentParams, method: str, streams: BagStreams) -> Schedule:
    """Fit ``method``'s schedule to the turn that the bag holds, by what the method's estimator
    answers (``turn_times(p)``: whether it turns; ``follows_any_turn(p)``: whether it takes a
    turn whenever it comes):

    * ``kalman_two_position`` (turns, a Kalman model) follows the gimbal through a turn
      whenever it comes: it runs as it would live.
    * ``double`` (turns, no model: fixed windows around its turn) averages the last
      ``window_s`` of position 1 before the turn and of position 2 before it solves.  When
      the bag turns before ``position1_time_s`` (it was recorded for another schedule),
      position 1 ends at the recorded turn; when the bag ends earlier than
      ``position2_time_s`` after the turn, position 2 ends with the bag.  A turn at or after
      ``position1_time_s`` keeps the schedule: live, the estimator stops averaging when it
      asks for the turn, and the service takes a moment to start it.
    * ``single`` and ``kalman`` (they never turn) are one-position methods (the
      single-position filter does not model a turn): they are fed position 1 only, up to the
      recorded turn.

    Parameters
    ----------
    p : AlignmentParams
    method : str
        One of :data:`gyrocompass_ros.core.params.METHODS`.
    streams : BagStreams

    Returns
    -------
    Schedule
    """
    cls = estimator_class(method)
    one_position = cls.turn_times(p) is None         # single, kalman: the schedule never turns
    follows_turns = cls.follows_any_turn(p)
    recorded = turns(streams, p)
    n = len(streams)
    e = streams.elapsed
    if not recorded:
        if one_position:
            return Schedule(p, n)
        if follows_turns:
            return Schedule(p, n, note='no turn in the bag: one position, heading and east '
                            'drift are not separable')
        return Schedule(p, n, problem='no turn in the bag')
    first, stop = recorded[0]
    if first == 0:
        return Schedule(p, n, problem='the bag starts in a turn')
    turn = f'the turn at {e[first - 1]:.1f} s'
    if one_position:
        return Schedule(p, first, note=f'one position: fed up to {turn}')
    if follows_turns:
        return Schedule(p, n)
    if stop >= n:
        return Schedule(p, n, problem=f'the bag ends in {turn}')
    end1, after = float(e[first - 1]), float(e[-1] - e[stop])
    changes, notes = {}, []
    if end1 < p.position1_time_s:
        changes['position1_time_s'] = end1
        notes.append(f'position 1 ends at {turn} (not at position1_time_s = {p.position1_time_s:g} s)')
    if after < p.position2_time_s:
        changes['position2_time_s'] = after
        notes.append(f'position 2 ends with the bag, {after:.1f} s after the turn (not '
                     f'position2_time_s = {p.position2_time_s:g} s)')
    if not changes:
        return Schedule(p, n)
    try:
        fitted = p.replace(**changes)
    except ParameterError:
        return Schedule(p, n, problem=(
            f'{turn} leaves {end1:.1f} s before and {after:.1f} s after it; each position '
            f'needs at least window_s = {p.window_s:g} s'))
    return Schedule(fitted, n, note='; '.join(notes))


# ---------------------------------------------------------------- replay
def run_over_samples(estimator: Estimator, streams: BagStreams, samples: int | None = None,
                     progress: Callable[[int, int], None] | None = None) -> Trace:
    """Feed recorded samples to an estimator, as the alignment node does; return its Trace.

    Each sample goes to ``estimator.update`` (time = header stamp in seconds), then
    ``wants_index()`` is asked as the node asks it (so the schedule's state is the
    node's), but nothing can turn: the estimator follows the recorded gimbal.

    Parameters
    ----------
    estimator : Estimator
        A fresh estimator (``batch = 1``).
    streams : BagStreams
    samples : int, optional
        Feed only the first ``samples`` (all by default).
    progress : callable, optional
        ``progress(samples_fed, samples_total)``.

    Returns
    -------
    Trace
        ``t`` is the time since the first sample; arrays have one run (``(T, 1)``);
        ``error`` is nan without truth.  ``extra['phase']`` holds the phase per sample
        and ``extra['time_index_wanted']`` when the schedule asked for the turn.
    """
    s = streams if samples is None else streams.head(samples)
    n = len(s)
    readings = (Readings(t=s.t[i], tilt=s.tilt[i:i + 1], velocity=s.velocity[i:i + 1],
                         gimbal_angle=s.gimbal_angle[i:i + 1], gimbal_rate=s.gimbal_rate[i:i + 1])
                for i in range(n))
    fed = drive([estimator], readings, progress=progress, total=n)
    truth = s.truth_heading if s.truth_heading is not None else np.full(n, np.nan)
    trace = fed.trace(0, estimator, s.elapsed, truth[:, None])
    trace.extra = {'phase': [r[4] for r in fed.outputs[0]], 'time_index_wanted': fed.wanted_s[0]}
    return trace


def live_trace(streams: BagStreams, p: AlignmentParams) -> Trace | None:
    """The alignment node's live output recorded in the bag, as a Trace (None if absent).

    ``sigma`` is the published one (the node reports ``unaligned_sigma_deg`` until it is
    aligned), the drift sigmas are unknown (nan), and ``time_aligned`` is the first time
    the published sigma is below ``aligned_sigma_deg``.
    """
    if streams.live_heading is None:
        return None
    n = len(streams)
    heading = streams.live_heading[:, :1]
    sigma = streams.live_heading[:, 1:]
    truth = streams.truth_heading if streams.truth_heading is not None else np.full(n, np.nan)
    drift = (streams.live_drift if streams.live_drift is not None else np.full((n, 2), np.nan))
    aligned = np.flatnonzero(sigma[:, 0] < p.aligned_sigma_deg * DEG)
    e = streams.elapsed
    return Trace(name='alignment_node', t=e, heading=heading, sigma=sigma,
                 error=wrap_pi(heading - truth[:, None]), drift=drift[:, None, :],
                 drift_sigma=np.full((n, 1, 2), np.nan),
                 time_aligned=float(e[aligned[0]]) if aligned.size else None,
                 extra={'phase': [''] * n, 'time_index_wanted': None})
