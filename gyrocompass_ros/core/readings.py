"""What an estimator sees, and the one component that turns sensor messages into it.

:class:`Readings` is one instant's estimator input (no truth).  :class:`InputGate`
takes the three sensor streams message by message -- accelerometer angles, integrator
outputs, gimbal angle and rate, each with its header stamp and frame -- checks each
message and matches them by stamp into complete :class:`Readings`, in stamp order.  It
knows nothing of ROS: the alignment node feeds it from its subscriptions, offline
tools from a bag or a model, so a faulty input gives the same answer everywhere.

Every message that is not used is counted by reason (:attr:`InputGate.rejected`):

``nonfinite``
    a NaN or Inf value;
``implausible``
    a finite value no platform of the schema's range can produce
    (:class:`Plausibility`, derived from the parameters);
``frame``
    a tilt or velocity message in another frame than the platform's;
``malformed``
    a gimbal message without the angle and rate of the azimuth joint (``values`` None);
``duplicate``
    a stamp the topic already delivered, with the same values;
``conflict``
    a stamp the topic already delivered, with other values (a forgery, or a driver
    that re-sends): the sample at that stamp is dropped, whichever message came first;
``out_of_order``
    a stamp at or before the last sample fed;
``future``
    a stamp too far ahead of the clock (in flight from before a clock jump).

A complete sample is used once every topic has delivered a later stamp (one step of
latency), so the second message of a stamp is seen before its sample is used: there is
no first-come-wins (:meth:`InputGate.flush` hands over what is held at a stream's end).
Samples whose partner messages never arrive are counted as :attr:`unmatched`; gaps in
the matched samples (an interval over 1.5 steps) as :attr:`gaps`, with the steps
missing in :attr:`missing`.  Gaps are not errors here: the estimators propagate over the
real interval, and restart beyond ``max_gap_s``.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..contract import GIMBAL_JOINT, PLATFORM_FRAME
from .params import AlignmentParams, PlatformParams
from .units import DEG, DEG_PER_H, EARTH_RADIUS, EARTH_RATE

TILT, VELOCITY, GIMBAL = 'tilt', 'velocity', 'gimbal'
ROLES = (TILT, VELOCITY, GIMBAL)
MAX_PENDING = 256          # incomplete samples kept while waiting for their partners
REASONS = ('nonfinite', 'implausible', 'frame', 'malformed', 'duplicate', 'conflict', 'out_of_order',
           'future')


@dataclass(frozen=True)
class Readings:
    """One instant's estimator input, with a leading run axis (``B = 1`` for a node).

    Attributes
    ----------
    t : float
        Stamp [s].
    tilt, velocity : ndarray (B, 2)
        Accelerometer angles [rad] and integrator outputs [m/s], platform axes.
    gimbal_angle, gimbal_rate : ndarray (B,)
        Angle-sensor reading of the platform against the vehicle [rad] and its rate [rad/s].
    stamp_ns : int
        The stamp in integer nanoseconds, exactly as received (0 if there was none).
    """
    t: float
    tilt: np.ndarray
    velocity: np.ndarray
    gimbal_angle: np.ndarray
    gimbal_rate: np.ndarray
    stamp_ns: int = 0

    def feed(self, estimator) -> None:
        """Give these readings to an estimator."""
        estimator.update(self.t, self.tilt, self.velocity, self.gimbal_angle, self.gimbal_rate)


class Offered(NamedTuple):
    """What :meth:`InputGate.offer` made of one message.

    Attributes
    ----------
    samples : tuple of Readings
        The samples the message released, oldest first (usually none or one).
    reason : str
        Why the message was rejected (one of :data:`REASONS`), '' if it was taken.
    detail : str
        The rejection in words ('' if it was taken).
    """
    samples: tuple[Readings, ...] = ()
    reason: str = ''
    detail: str = ''

    @property
    def readings(self) -> Readings | None:
        """The newest sample released, or None."""
        return self.samples[-1] if self.samples else None


@dataclass(frozen=True)
class Plausibility:
    """Bounds no reading of a platform in the schema's range can exceed.

    ``tilt_rad``: twice the largest initial tilt the schema admits (the loop only
    levels).  ``velocity_m_s``: the positional path at that tilt (``k_n alpha``) and the
    integral path's steady state at the largest drift, both doubled.  ``gimbal_rate``:
    twice the slew rate plus a 45 deg swing at a 1 s period.
    """
    tilt_rad: float
    velocity_m_s: float
    gimbal_rate_rad_s: float

    @classmethod
    def from_params(cls, p: AlignmentParams) -> Plausibility:
        fields = PlatformParams.field_map()
        tilt = 2.0 * fields['initial_tilt_x_deg'].metadata['max'] * DEG
        drift = fields['drift_x_deg_h'].metadata['max'] * DEG_PER_H
        velocity = 2.0 * (p.k_n_m_s * tilt + EARTH_RADIUS * (EARTH_RATE + drift))
        rate = 2.0 * p.slew_rate_deg_s * DEG + 45.0 * DEG * 2 * np.pi
        return cls(tilt, velocity, rate)

    def problem(self, role: str, values) -> str:
        """Why ``values`` of ``role`` cannot be a reading ('' if they can)."""
        if type(values) is tuple:           # one message's two floats (_float_pair)
            a, b = abs(values[0]), abs(values[1])
            if role == TILT and max(a, b) > self.tilt_rad:
                return f'tilt {max(a, b):.3g} rad beyond {self.tilt_rad:.3g} rad'
            if role == VELOCITY and max(a, b) > self.velocity_m_s:
                return f'velocity {max(a, b):.3g} m/s beyond {self.velocity_m_s:.3g} m/s'
            if role == GIMBAL and b > self.gimbal_rate_rad_s:
                return f'gimbal rate {b:.3g} rad/s beyond {self.gimbal_rate_rad_s:.3g} rad/s'
            return ''
        v = np.abs(np.asarray(values, float))
        if role == TILT and np.any(v > self.tilt_rad):
            return f'tilt {np.max(v):.3g} rad beyond {self.tilt_rad:.3g} rad'
        if role == VELOCITY and np.any(v > self.velocity_m_s):
            return f'velocity {np.max(v):.3g} m/s beyond {self.velocity_m_s:.3g} m/s'
        if role == GIMBAL and np.any(v[..., 1] > self.gimbal_rate_rad_s):
            return f'gimbal rate {np.max(v[..., 1]):.3g} rad/s beyond {self.gimbal_rate_rad_s:.3g} rad/s'
        return ''


def _float_pair(values) -> tuple[float, float] | None:
    """``values`` as two Python floats when they are one message's pair (a tuple or list of
    two numbers), else None (arrays with a run axis take the numpy path)."""
    if type(values) in (tuple, list) and len(values) == 2:
        try:
            return float(values[0]), float(values[1])
        except (TypeError, ValueError):
            return None
    return None


class InputGate:
    """Check sensor messages and match them by stamp into :class:`Readings`.

    Parameters
    ----------
    p : AlignmentParams
        For the plausibility bounds and the step (gap counting).
    frame_id : str
        The frame tilt and velocity must be in; a gimbal message may leave it empty.
    max_future_s : float or None
        With a clock (``offer(..., now_ns=...)``), stamps more than this ahead of it
        are rejected.

    Attributes
    ----------
    rejected : collections.Counter
        Messages not used, by reason (see the module docstring).
    unmatched, gaps, missing, fed : int
    last_detail : str
        The reason of the last rejection, in words.
    """

    def __init__(self, p: AlignmentParams, frame_id: str = PLATFORM_FRAME,
                 max_future_s: float | None = None):
        self.step_s = p.step_s
        self.frame_id = frame_id
        self.max_future_s = max_future_s
        self.limits = Plausibility.from_params(p)
        self.rejected: Counter[str] = Counter()
        self.unmatched = self.gaps = self.missing = self.fed = 0
        self.last_detail = self._why = ''
        self.reset()

    def reset(self) -> None:
        """Forget the pending messages and stamps (not the counters): a restart."""
        self._pending: dict[int, dict[str, tuple]] = {}
        self._conflicted: set[int] = set()
        # per topic, the newest stamp it delivered (None before any)
        self.last_stamp: dict[str, int | None] = dict.fromkeys(ROLES)
        self.last_fed: int | None = None
        self.first_stamp: int | None = None

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected[reason] += 1
        self._why = detail
        self.last_detail = f'{reason}: {detail}'

    def check(self, role: str, stamp_ns: int, frame_id: str, values, now_ns: int | None = None) -> str:
        """The rejection reason of a message ('' if it is usable); counts it if rejected.

        ``values`` None is a message the caller could not read (a gimbal message without
        the azimuth joint's angle and rate): ``malformed``.  A second message of a pending
        stamp with other values is a ``conflict``: the sample at that stamp is dropped."""
        if values is None:
            self._reject('malformed', f"no angle and rate of joint '{GIMBAL_JOINT}'" if role == GIMBAL
                         else f'{role} without values')
            return 'malformed'
        pair = _float_pair(values)
        if pair is not None:                 # a node's message: two floats, no numpy on them
            finite = math.isfinite(pair[0]) and math.isfinite(pair[1])
        else:
            arr = np.asarray(values, float)
            finite = bool(np.all(np.isfinite(arr)))
        if not finite:
            self._reject('nonfinite', f'{role} {values}')
            return 'nonfinite'
        why = self.limits.problem(role, pair if pair is not None else arr)
        if why:
            self._reject('implausible', why)
            return 'implausible'
        if frame_id != self.frame_id and not (role == GIMBAL and frame_id == ''):
            self._reject('frame', f"{role} in frame '{frame_id}', expected '{self.frame_id}'")
            return 'frame'
        if stamp_ns in self._conflicted:
            self._reject('conflict', f'{role} stamp {stamp_ns * 1e-9:.3f} s: its sample was dropped')
            return 'conflict'
        entry = self._pending.get(stamp_ns)
        if entry is not None and role in entry:
            if np.array_equal(np.asarray(entry[role], float), np.asarray(values, float)):
                self._reject('duplicate', f'{role} stamp {stamp_ns * 1e-9:.3f} s again')
                return 'duplicate'
            # two readings for one instant: neither can be trusted, whichever came first
            del self._pending[stamp_ns]
            self._conflicted.add(stamp_ns)
            self.unmatched += 1
            self._reject('conflict', f'{role} stamp {stamp_ns * 1e-9:.3f} s again with other values: '
                         'the sample is dropped')
            return 'conflict'
        if self.last_fed is not None and stamp_ns <= self.last_fed:
            if stamp_ns == self.last_fed:
                self._reject('duplicate', f'{role} stamp {stamp_ns * 1e-9:.3f} s again (used)')
                return 'duplicate'
            self._reject('out_of_order', f'{role} stamp {stamp_ns * 1e-9:.3f} s, not after the sample '
                         f'used at {self.last_fed * 1e-9:.3f} s')
            return 'out_of_order'
        if now_ns is not None and self.max_future_s is not None and \
                stamp_ns > now_ns + self.max_future_s * 1e9:
            self._reject('future', f'{role} stamp {stamp_ns * 1e-9:.3f} s ahead of the clock '
                         f'{now_ns * 1e-9:.3f} s' + (' (no clock yet?)' if now_ns == 0 else ''))
            return 'future'
        return ''

    def offer(self, role: str, stamp_ns: int, frame_id: str, values,
              now_ns: int | None = None) -> Offered:
        """One message: the samples it releases, or why it was rejected.

        ``values`` is ``(x, y)`` for tilt and velocity, ``(angle, rate)`` for the gimbal
        (or arrays with a leading run axis), None for a message that could not be read.
        A complete sample is released once every topic has delivered a later stamp.
        """
        reason = self.check(role, stamp_ns, frame_id, values, now_ns)
        if reason:
            return Offered((), reason, self._why)
        last = self.last_stamp[role]
        self.last_stamp[role] = stamp_ns if last is None else max(last, stamp_ns)
        if self.first_stamp is None:
            self.first_stamp = stamp_ns
        self._pending.setdefault(stamp_ns, {})[role] = values
        if len(self._pending) > MAX_PENDING:
            del self._pending[min(self._pending)]
            self.unmatched += 1
        return Offered(self._release(final=False))

    def flush(self) -> tuple[Readings, ...]:
        """The complete samples still held (a stream's end: no later stamp will come)."""
        return self._release(final=True)

    def _release(self, final: bool) -> tuple[Readings, ...]:
        """The complete samples every topic has moved past (all of them if ``final``), in
        stamp order; incomplete ones before a released one can no longer complete."""
        stamps = [s for s in self.last_stamp.values() if s is not None]
        frontier = min(stamps) if len(stamps) == len(ROLES) else None
        out = []
        for stamp in sorted(self._pending):
            if not final and (frontier is None or stamp >= frontier):
                break
            if len(self._pending[stamp]) == len(ROLES):
                out.append(self._complete(stamp))
        return tuple(out)

    def _complete(self, stamp_ns: int) -> Readings:
        """The sample at ``stamp_ns``; older incomplete ones are dropped."""
        for older in [s for s in self._pending if s < stamp_ns]:
            del self._pending[older]
            self.unmatched += 1
        self._conflicted = {s for s in self._conflicted if s > stamp_ns}
        entry = self._pending.pop(stamp_ns)
        if self.last_fed is not None:
            dt = (stamp_ns - self.last_fed) * 1e-9
            if dt > 1.5 * self.step_s:
                self.gaps += 1
                self.missing += int(round(dt / self.step_s)) - 1
        self.last_fed = stamp_ns
        self.fed += 1
        tilt = np.asarray(entry[TILT], float).reshape(-1, 2)
        velocity = np.asarray(entry[VELOCITY], float).reshape(-1, 2)
        gimbal = np.asarray(entry[GIMBAL], float).reshape(-1, 2)
        return Readings(stamp_ns * 1e-9, tilt, velocity, gimbal[:, 0].copy(), gimbal[:, 1].copy(), stamp_ns)

    @property
    def held(self) -> bool:
        """A complete sample waits for every topic to move past its stamp."""
        return any(len(entry) == len(ROLES) for entry in self._pending.values())

    @property
    def pending(self) -> int:
        return len(self._pending)
