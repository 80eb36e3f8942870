"""The strapdown alignment of a live IMU, without ROS: what the ``alignment`` node does with
``sensor_msgs/Imu`` (``input: imu``), so a test, a bag replay and the node run the same code.

:class:`StrapdownSession` takes batches of decoded messages (:class:`~.wire.ImuBatch`) and

1. checks them with the one strapdown input gate (:class:`~.imu.ImuGate`, vectorised:
   non-finite, implausible, wrong frame, repeated and backward stamps left out and counted)
   and cuts the accepted readings into blocks of ``filter_step_s`` (one filter step each: the
   estimator integrates the samples of a block with coning and sculling corrections, so the
   filter runs at 1 Hz of stamps whatever the IMU rate);
2. watches a live driver's quirks and says so, never with a misleading heading:

   - covariance fields all zero (unknown) or -1 (not provided): the grade's noise is used;
     the status says which (``gyro_covariance``, ``accel_covariance``);
   - stamps that repeat or go backwards: rejected and counted; the status is degraded;
   - a rate that changes (the stamps' rate off ``sample_rate_hz`` by more than
     ``rate_tolerance`` in two blocks running): the alignment restarts at the measured
     rate, or (outside the schema's 100-1000 Hz) stops with an error;
   - a frame that does not match ``imu_frame_id``: rejected; an error while nothing else comes;
   - an IMU that is not parked (the mean specific force of a block moves by more than
     ``not_parked_force_m_s2`` from the block before, or off normal gravity, or the
     zero-velocity innovation exceeds ``not_parked_velocity_m_s``): the alignment restarts
     and the heading is published as unknown (sigma ``unaligned_sigma_deg``) until the IMU
     has looked parked for ``parked_settle_s``;
3. feeds the blocks to the strapdown estimator (``core.strapdown.estimators``: coarse in the
   inertial frame, then the fine Kalman filter, rotations found from the gyros);
4. plans the rotations about the vertical (``rotation_count`` from ``rotation_time_s``, then
   every ``rotation_period_s`` of alignment time): :meth:`StrapdownSession.rotation_due` says
   when one is wanted, and the node commands a turntable or tells the user
   (:class:`RotationPlan`);
5. gives one :class:`Estimate` per block (heading, roll and pitch with their sigmas, the
   REP-103 quaternion) and the status (:meth:`StrapdownSession.status`: the platform
   alignment's levels and key/values, plus the strapdown's).

Frames: the estimator's attitude is IMU (b) to NED; the vehicle (v: x forward, y right, z
down) is b rotated back by the mounting (``mount_*_deg``).  REP-103 wants ENU and the
vehicle's ``base_link`` x forward, y left, z up: ``C_enu_flu = T C_ned_frd D`` with ``T``
swapping north/east and flipping down, ``D = diag(1, -1, -1)``.
"""
from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..alignment_status import ERROR, OK, WARN, AlignmentSnapshot, alignment_status
from ..estimators.base import UNALIGNED_SIGMA
from ..schema import Schema, param
from ..units import DEG
from .earth import normal_gravity
from .estimators import StrapdownEstimator, make_strapdown
from .fine import PSI
from .imu import ImuBlock, ImuGate
from .params import UG, StrapdownAlignmentParams, mount_matrix
from .wire import ACCEL_COV, GYRO_COV, ImuBatch

INPUTS = ('platform', 'imu')
DEGRADED_HOLD_S = 30.0       # stamp time a rejection or gap keeps the status degraded
RATE_BLOCKS = 2              # blocks running off the rate before it counts as changed
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
D_FRD_FLU = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class ImuInputParams(Schema):
    """The alignment node's options for a strapdown IMU (``input: imu``)."""
    input: str = param('platform', '', "what the alignment aligns: 'platform' (the gimballed platform's "
                       "topics) or 'imu' (a strapdown IMU's sensor_msgs/Imu on imu/data_raw)",
                       choices=INPUTS, read_only=True)
    imu_frame_id: str = param('imu_link', '', "frame_id the IMU messages must carry ('' = any)",
                              read_only=True)
    rate_tolerance: float = param(0.05, '1', "the stamps' rate off sample_rate_hz by more than this "
                                  'fraction is a rate change: the alignment restarts at the measured rate',
                                  min=0.001, max=1.0)
    not_parked_force_m_s2: float = param(0.1, 'm/s^2', "a block's mean specific force moving this much "
                                         'from the block before (or from normal gravity) means the vehicle '
                                         'moves', min=1e-3, max=100.0)
    not_parked_velocity_m_s: float = param(0.05, 'm/s', 'a zero-velocity innovation beyond this means the '
                                           'vehicle moves', min=1e-4, max=100.0)
    parked_settle_s: float = param(10.0, 's', 'after a movement, the IMU must look parked this long before '
                                   'the alignment starts again', min=0.0, max=3600.0)
    rotation_count: int = param(1, '1', 'rotations about the vertical to ask for (a turntable service, or '
                                'the log and diagnostics when there is none); 0: one position',
                                min=0, max=100)
    rotation_time_s: float = param(60.0, 's', 'alignment time of the first rotation', min=0.0, max=86400.0)
    rotation_period_s: float = param(180.0, 's', "from one rotation's start to the next's", min=1.0,
                                     max=86400.0)
    rotation_angle_deg: float = param(180.0, 'deg', 'angle of each rotation (signed; clockwise > 0)',
                                      min=-720.0, max=720.0)
    rotation_retry_s: float = param(5.0, 's', 'a refused or unanswered rotation call is tried again after '
                                    'this much alignment time', min=0.01, max=3600.0)
    rotation_attempts: int = param(3, '1', 'rotation calls before the user is asked to turn the vehicle',
                                   min=1, max=100)
    unaligned_sigma_deg: float = param(180.0, 'deg', 'yaw sigma given in alignment/heading until aligned '
                                       '(and while the vehicle moves)', min=0.0, min_open=True, max=1e6)


@dataclass
class Estimate:
    """What the node publishes after a block.

    ``heading`` [rad, clockwise from north], ``sigma`` [rad] as published (the unaligned sigma
    until aligned); ``roll``, ``pitch`` the vehicle's (NED, ZYX) [rad] with their sigmas;
    ``quaternion`` the REP-103 orientation (ENU, ``base_link`` FLU) ``(x, y, z, w)``;
    ``gyro_bias`` the estimated gyro bias in the IMU's axes [rad/s].
    """
    stamp_ns: int
    heading: float
    sigma: float
    roll: float
    pitch: float
    roll_sigma: float
    pitch_sigma: float
    quaternion: np.ndarray
    gyro_bias: np.ndarray
    aligned: bool


def dcm_to_quaternion(C) -> np.ndarray:
    """``(x, y, z, w)`` of a rotation matrix, ``w >= 0`` (Shepperd's method)."""
    C = np.asarray(C, float)
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    k = int(np.argmax([tr, C[0, 0], C[1, 1], C[2, 2]]))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = np.array([(C[2, 1] - C[1, 2]) / s, (C[0, 2] - C[2, 0]) / s, (C[1, 0] - C[0, 1]) / s, s / 4])
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + C[0, 0] - C[1, 1] - C[2, 2])
        q = np.array([s / 4, (C[0, 1] + C[1, 0]) / s, (C[0, 2] + C[2, 0]) / s, (C[2, 1] - C[1, 2]) / s])
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 - C[0, 0] + C[1, 1] - C[2, 2])
        q = np.array([(C[0, 1] + C[1, 0]) / s, s / 4, (C[1, 2] + C[2, 1]) / s, (C[0, 2] - C[2, 0]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 - C[0, 0] - C[1, 1] + C[2, 2])
        q = np.array([(C[0, 2] + C[2, 0]) / s, (C[1, 2] + C[2, 1]) / s, s / 4, (C[1, 0] - C[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def rep103_quaternion(C_nv) -> np.ndarray:
    """The REP-103 orientation (ENU, vehicle x forward, y left, z up) of ``C_nv`` (vehicle FRD to NED)."""
    return dcm_to_quaternion(T_NED_ENU @ np.asarray(C_nv, float) @ D_FRD_FLU)


@dataclass
class RotationPlan:
    """The rotations the alignment asks for, in alignment (elapsed) time, and what came of each.

    ``state`` per rotation: ``pending``, ``requested`` (a call is out), ``commanded`` (the
    turntable said yes), ``asked`` (no turntable: the user was told to turn the vehicle),
    ``seen`` (the gyros saw it).  ``attempts`` counts the calls for the rotation due.
    """
    times: list
    retry_s: float = 5.0
    max_attempts: int = 3
    state: list = field(default_factory=list)
    attempts: int = 0
    retry_at: float | None = None

    def __post_init__(self):
        self.state = ['pending'] * len(self.times)

    @property
    def current(self) -> int | None:
        """The first rotation not yet seen by the gyros, or None."""
        for j, s in enumerate(self.state):
            if s != 'seen':
                return j
        return None

    def due(self, elapsed: float) -> int | None:
        """The rotation to call for now (its index), or None."""
        j = self.current
        if j is None or elapsed < self.times[j] or self.state[j] in ('requested', 'commanded', 'asked'):
            return None
        if self.retry_at is not None and elapsed < self.retry_at:
            return None
        return j

    def seen(self, count: int) -> None:
        """The gyros have seen ``count`` rotations since the start."""
        for j in range(min(count, len(self.state))):
            if self.state[j] != 'seen':
                self.state[j] = 'seen'
                self.attempts, self.retry_at = 0, None

    def failed(self, elapsed: float) -> bool:
        """A call was refused or unanswered; True once the calls are given up (the user is asked)."""
        j = self.current
        self.retry_at = elapsed + self.retry_s
        if j is not None and self.attempts >= self.max_attempts:
            self.state[j] = 'asked'
            return True
        if j is not None:
            self.state[j] = 'pending'
        return False

    def describe(self) -> str:
        j = self.current
        if not self.times:
            return 'none (one position)'
        if j is None:
            return f'all {len(self.times)} seen'
        what = {'pending': f'due at {self.times[j]:.1f} s', 'requested': 'requested from the turntable',
                'commanded': 'commanded: the turntable turns', 'asked': 'turn the vehicle now (no turntable)'}
        return f'{j + 1} of {len(self.times)}: {what[self.state[j]]}'


def _covariance_kind(cov: np.ndarray) -> str:
    """How a driver filled a 3x3 covariance field: ``not provided`` (-1), ``unknown`` (zeros), ``given``."""
    if cov[0] == -1.0:
        return 'not provided (-1)'
    if not np.any(cov):
        return 'unknown (all zero)'
    return 'given'


class StrapdownSession:
    """One IMU's alignment (module docstring).  ``ap`` the estimator's parameters, ``o`` the
    input options; :meth:`offer` a batch of messages, :meth:`status` the diagnostics.

    Attributes
    ----------
    estimator : StrapdownEstimator
    gate : ImuGate
    restarts : int, alignments started again (a rate change, a movement, a gap...) since the start
    events : list of (level, message), log lines since the caller last cleared them
    """

    def __init__(self, ap: StrapdownAlignmentParams, o: ImuInputParams | None = None):
        self.o = o or ImuInputParams()
        self.ap = ap
        self.g = normal_gravity(ap.latitude_deg * DEG, ap.height_m)
        self.C_bv = mount_matrix(ap).T
        self.gate = ImuGate(ap.sample_rate_hz, ap.filter_step_s, frame_id=self.o.imu_frame_id or None)
        self.estimator: StrapdownEstimator = make_strapdown(ap, 1)
        self.events: list[tuple[str, str]] = []
        self.restarts = 0
        self.last_restart = ''
        self.received = 0
        self.malformed = 0
        self.covariance = {'gyro': '-', 'accel': '-'}
        self.wrong_frame = ''
        self.measured_rate = math.nan
        self.rate_error = ''               # a rate the alignment cannot run at
        self._rate_off = 0
        self.moving = False
        self.moving_reason = ''
        self._still_since: float | None = None
        self._f_prev: np.ndarray | None = None
        self.last_stamp_s = math.nan
        self._degraded_at = -math.inf
        self._seen_rejections = 0
        self._seen_gaps = 0
        self._accepted_since_frame = 0
        self.stale: list[str] = []
        self.rotation_note = ''
        self.estimate: Estimate | None = None
        self._new_plan()

    # ------------------------------------------------------------------ state
    def _new_plan(self) -> None:
        o = self.o
        times = [o.rotation_time_s + j * o.rotation_period_s for j in range(o.rotation_count)]
        self.plan = RotationPlan(times, o.rotation_retry_s, o.rotation_attempts)

    def restart(self, reason: str, level: str = 'warning') -> None:
        """Start the alignment again from the next block (the counters stay)."""
        self.estimator.reset()
        self.gate.flush()
        self.gate._start = None
        self.restarts += 1
        self.last_restart = reason
        self._new_plan()
        self.events.append((level, f'alignment restarted: {reason}'))

    @property
    def samples(self) -> int:
        return self.gate.fed

    @property
    def aligned(self) -> bool:
        return self.estimator.time_aligned is not None and not self.moving

    @property
    def result(self) -> str:
        est = self.estimator
        if self.aligned:
            return 'aligned'
        if est.t0 is not None and est.elapsed >= self.ap.duration_s:
            return 'failed'
        return 'aligning'

    @property
    def phase(self) -> str:
        if self.moving:
            return 'not parked'
        if self.estimator.t0 is None:
            return 'waiting'
        return self.estimator.phase

    @property
    def degraded(self) -> bool:
        return self.last_stamp_s - self._degraded_at <= DEGRADED_HOLD_S

    # ------------------------------------------------------------------ input
    def offer(self, batch: ImuBatch) -> list[Estimate]:
        """Take a batch of decoded messages; the estimates of the blocks it completed."""
        n = len(batch)
        self.received += n + batch.malformed
        self.malformed += batch.malformed
        if n == 0:
            return []
        last = batch.values[-1]
        self.covariance = {'gyro': _covariance_kind(last[GYRO_COV]),
                           'accel': _covariance_kind(last[ACCEL_COV])}
        want = self.gate.frame_id
        frame_ok = None
        if want is not None:
            first = batch.frame_id[0]
            if batch.frame_id.count(first) == n:           # one frame in the whole batch (a driver's stream)
                frame_ok = np.full(n, first == want)
            else:
                frame_ok = np.fromiter((f == want for f in batch.frame_id), bool, n)
            if not frame_ok.all():
                self.wrong_frame = batch.frame_id[int(np.flatnonzero(~frame_ok)[-1])]
        fed_before = self.gate.fed
        blocks = self.gate.offer_many(batch.stamp_ns, frame_ok, batch.gyro, batch.accel)
        if self.gate.fed != fed_before and self.gate._last is not None:
            self.last_stamp_s = self.gate._last * 1e-9
            self._accepted_since_frame = self.gate.fed
        rejected = sum(self.gate.rejected.values()) + self.malformed
        if rejected != self._seen_rejections or self.gate.gaps != self._seen_gaps:
            if math.isfinite(self.last_stamp_s):
                self._degraded_at = self.last_stamp_s
            self._report_rejections(rejected)
        out = []
        for blk in blocks:
            e = self._block(blk)
            if e is not None:
                out.append(e)
        return out

    def _report_rejections(self, rejected: int) -> None:
        before = self._seen_rejections
        self._seen_rejections = rejected
        gaps, self._seen_gaps = self.gate.gaps, self.gate.gaps
        if rejected != before and (before == 0 or rejected // 1000 != before // 1000):
            reasons = ', '.join(f'{k} {v}' for k, v in sorted(self.gate.rejected.items()) if v)
            if self.malformed:
                reasons += f', malformed {self.malformed}'
            frame = (f" (frame '{self.wrong_frame}', expected '{self.gate.frame_id}')"
                     if self.gate.rejected['frame'] else '')
            self.events.append(('warning', f'IMU messages rejected: {reasons}{frame}'))
        if gaps and gaps != getattr(self, '_gaps_logged', 0) and (gaps == 1 or gaps % 100 == 0):
            self._gaps_logged = gaps
            self.events.append(('warning', f'{gaps} gaps in the IMU stamps so far; the estimator propagates '
                                "over each interval's real length"))

    def _block(self, blk: ImuBlock) -> Estimate | None:
        t = blk.t
        if t.size >= 3:
            rate = 1.0 / float(np.median(np.diff(t)))
            self.measured_rate = rate
            if abs(rate / self.ap.sample_rate_hz - 1.0) > self.o.rate_tolerance:
                self._rate_off += 1
                if self._rate_off >= RATE_BLOCKS:
                    self._rate_changed(rate)
                    return self._estimate(int(round(t[-1] * 1e9)))
            else:
                self._rate_off = 0
        if self.rate_error:
            return self._estimate(int(round(t[-1] * 1e9)))
        if self._parked_check(blk):
            return self._estimate(int(round(t[-1] * 1e9)))
        est = self.estimator
        restarts = est.restarts
        est.update_sample(blk)
        for ev in est.events:
            self.events.append(('error' if 'not finite' in ev else 'warning', f'alignment {ev}'))
            self.last_restart = ev
        est.events.clear()
        if est.restarts != restarts:
            self.restarts += 1
            self._new_plan()
        y = est.y[0]
        if np.all(np.isfinite(y)) and float(np.max(np.abs(y))) > self.o.not_parked_velocity_m_s:
            v = float(np.max(np.abs(y)))
            self._moved(f'velocity {v:.3g} m/s against zero at t = {t[-1]:.1f} s', t[-1])
        self.plan.seen(est.rotations)
        return self._estimate(int(round(t[-1] * 1e9)))

    def _rate_changed(self, rate: float) -> None:
        fields = StrapdownAlignmentParams.field_map()
        lo, hi = fields['sample_rate_hz'].metadata['min'], fields['sample_rate_hz'].metadata['max']
        self._rate_off = 0
        if not lo <= rate <= hi:
            if not self.rate_error:
                self.rate_error = (f'IMU rate {rate:.1f} Hz outside the {lo:g}-{hi:g} Hz the alignment '
                                   'supports')
                self.events.append(('error', self.rate_error + '; no heading'))
                self.estimator.reset()
            return
        old = self.ap.sample_rate_hz
        self.rate_error = ''
        self.ap = dataclasses.replace(self.ap, sample_rate_hz=round(rate, 1))
        self.estimator = make_strapdown(self.ap, 1)
        self.gate.h = 1.0 / self.ap.sample_rate_hz
        self._degraded_at = self.last_stamp_s
        self.restart(f'the IMU rate changed from {old:g} Hz to {rate:.1f} Hz')

    def _parked_check(self, blk: ImuBlock) -> bool:
        """True while the vehicle is taken as moving (the block is not fed)."""
        f = blk.accel[0]
        if blk.increments:
            f = f / np.diff(np.concatenate([[blk.t[0] - self.gate.h], blk.t]))[:, None]
        fbar = f.mean(axis=0)
        prev, self._f_prev = self._f_prev, fbar
        step = 0.0 if prev is None else float(np.linalg.norm(fbar - prev))
        off_g = abs(float(np.linalg.norm(fbar)) - self.g)
        lim = self.o.not_parked_force_m_s2
        moving_now = step > lim or off_g > 5.0 * lim + 3.0 * self.ap.accel_bias_ug * UG
        t_end = float(blk.t[-1])
        if moving_now:
            what = (f'specific force moved {step:.3g} m/s^2 in a block' if step > lim
                    else f'specific force {off_g:.3g} m/s^2 off gravity')
            self._moved(f'{what} at t = {t_end:.1f} s', t_end)
            self._still_since = None
            return True
        if not self.moving:
            return False
        if self._still_since is None:
            self._still_since = float(blk.t[0])
        if t_end - self._still_since >= self.o.parked_settle_s:
            self.moving = False
            still = t_end - self._still_since
            self.events.append(('info', f'the IMU is parked again (still for {still:.1f} s): '
                                'the alignment starts again'))
            self.estimator.reset()
            return True          # this block only ended the wait; the next one starts the alignment
        return True

    def _moved(self, reason: str, t: float) -> None:
        if not self.moving:
            self.moving = True
            self.moving_reason = reason
            self.restart(f'not parked: {reason}; the heading is unknown until the IMU is still for '
                         f'{self.o.parked_settle_s:g} s', level='error')
        self._still_since = None
        self._degraded_at = t

    # ------------------------------------------------------------------ output
    def _estimate(self, stamp_ns: int) -> Estimate | None:
        """The estimate after a block: None before any heading; the last heading with no
        information while moving or without a usable rate."""
        est = self.estimator
        unaligned = math.radians(self.o.unaligned_sigma_deg)
        if self.moving or self.rate_error:
            if self.estimate is None:
                return None
            e = dataclasses.replace(self.estimate, stamp_ns=stamp_ns, sigma=max(unaligned, UNALIGNED_SIGMA),
                                    roll_sigma=max(self.estimate.roll_sigma, 10 * DEG),
                                    pitch_sigma=max(self.estimate.pitch_sigma, 10 * DEG), aligned=False)
            self.estimate = e
            return e
        C_nb = est.C_nb[0]
        heading = float(est.platform_azimuth[0])
        sigma = float(est.azimuth_sigma[0])
        if not (math.isfinite(heading) and np.all(np.isfinite(C_nb)) and sigma < UNALIGNED_SIGMA):
            return None
        C_nv = C_nb @ self.C_bv
        roll = math.atan2(C_nv[2, 1], C_nv[2, 2])
        pitch = -math.asin(max(-1.0, min(1.0, C_nv[2, 0])))
        rs, ps = self._tilt_sigmas(C_nv)
        aligned = est.time_aligned is not None
        e = Estimate(stamp_ns=stamp_ns, heading=heading % (2 * math.pi),
                     sigma=sigma if aligned else max(sigma, unaligned), roll=roll, pitch=pitch,
                     roll_sigma=rs, pitch_sigma=ps, quaternion=rep103_quaternion(C_nv),
                     gyro_bias=np.asarray(est.gyro_bias[0], float).copy(), aligned=aligned)
        self.estimate = e
        return e

    def _tilt_sigmas(self, C_nv) -> tuple[float, float]:
        """Roll and pitch sigmas [rad]: the filter's attitude error covariance about the vehicle's
        forward and right axes (levelled), or before the filter the coarse levelling's (the
        accelerometer bias over g)."""
        est = self.estimator
        floor = max(self.ap.accel_bias_ug * UG / self.g, 1e-7)
        if est.P is None:
            return floor, floor
        P = est.P[0][PSI, PSI]
        h = math.atan2(C_nv[1, 0], C_nv[0, 0])
        c, s = math.cos(h), math.sin(h)
        fwd, right = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
        infl = float(est.monitor.inflation[0])
        return (math.sqrt(max(float(fwd @ P @ fwd), 0.0)) * infl + 1e-9,
                math.sqrt(max(float(right @ P @ right), 0.0)) * infl + 1e-9)

    # ------------------------------------------------------------------ rotations
    def rotation_due(self) -> int | None:
        """The rotation to ask for now (index), or None."""
        if self.moving or self.rate_error or self.estimator.t0 is None:
            return None
        return self.plan.due(self.estimator.elapsed)

    # ------------------------------------------------------------------ status
    def status(self, stale=(), method_note: str = '') -> tuple[int, str, dict[str, str]]:
        """``(level, message, values)`` of the ``alignment`` diagnostic status."""
        est = self.estimator
        rejected = Counter(self.gate.rejected)
        rejected.update(getattr(est, 'rejected', Counter()))
        rejected['malformed'] += self.malformed
        e = self.estimate
        heading = e.heading if e is not None else math.nan
        drift = np.asarray(est.drift[0], float) if np.all(np.isfinite(est.drift[0])) else np.full(2, math.nan)
        snap = AlignmentSnapshot(
            method=self.ap.method, kalman_variant='', phase=self.phase, result=self.result,
            deadline_s=self.ap.duration_s, samples=self.samples, stamp_s=self.last_stamp_s, heading=heading,
            sigma=float(est.azimuth_sigma[0]) if not self.moving else UNALIGNED_SIGMA,
            elapsed=est.elapsed, time_aligned=est.time_aligned if not self.moving else None,
            drift=drift, drift_sigma=np.asarray(est.drift_sigma[0], float), rejected=rejected,
            rejected_samples=sum(self.gate.rejected.values()) + self.malformed, gaps=self.gate.gaps,
            missing=0,
            inconsistent=bool(np.any(est.inconsistent)), degraded=self.degraded,
            estimator_restarts=est.restarts, last_restart=self.last_restart, unmatched=0, stale=sorted(stale),
            index_given_up=False, index_status=self.plan.describe(), restarts=self.restarts)
        level, message, values = alignment_status(snap)
        if self.moving:
            level, message = ERROR, f'not parked: {self.moving_reason}; heading unknown until still'
        elif self.rate_error:
            level, message = ERROR, self.rate_error
        elif self.gate.rejected['frame'] and self.gate.fed == 0:
            level, message = ERROR, (f"frame '{self.wrong_frame}' does not match imu_frame_id "
                                     f"'{self.gate.frame_id}': every message rejected")
        elif self.samples == 0 and rejected['duplicate'] + rejected['out_of_order'] and not stale:
            level, message = ERROR, 'IMU stamps repeat or go backwards: no message usable'
        if level == OK and self.gate.rejected['frame']:
            level = WARN
        j = self.plan.current
        if j is not None and self.plan.state[j] == 'asked' and level < ERROR:
            level = max(level, WARN)
            message += f'; turn the vehicle {self.o.rotation_angle_deg:g} deg about the vertical now'
        if e is not None:
            values.update(roll_deg=f'{math.degrees(e.roll):.4f}', pitch_deg=f'{math.degrees(e.pitch):.4f}',
                          roll_sigma_deg=f'{math.degrees(e.roll_sigma):.4f}',
                          pitch_sigma_deg=f'{math.degrees(e.pitch_sigma):.4f}')
        values.update({
            'input': 'imu',
            'imu_rate_hz': f'{self.measured_rate:.2f}' if math.isfinite(self.measured_rate) else '',
            'sample_rate_hz': f'{self.ap.sample_rate_hz:g}',
            'gyro_covariance': self.covariance['gyro'], 'accel_covariance': self.covariance['accel'],
            'parked': 'no' if self.moving else 'yes', 'imu_frame': self.gate.frame_id or '(any)',
            'wrong_frame': self.wrong_frame, 'rotation': self.plan.describe(),
            'rotations_seen': str(est.rotations), 'messages': str(self.received),
        })
        if method_note:
            values['note'] = method_note
        return level, message, values
