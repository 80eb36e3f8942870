"""What a strapdown estimator consumes: blocks of IMU samples with their stamps.

:class:`ImuBlock` is ``n`` consecutive samples of ``B`` runs: rates (rad/s, m/s^2, at the
stamps) or increments (rad, m/s, over the interval ending at each stamp).  The model
yields them (``StrapdownModel.block``) and a bag's ``sensor_msgs/Imu`` messages are
grouped into them (:class:`ImuGate`), so the estimators see the same input either way.
``gimbal_angle`` is zero: a strapdown estimator's azimuth is the vehicle's heading, and
the offline feed loop (``core.procedure.drive``) reads ``heading(gimbal_angle)``.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

REASONS = ('nonfinite', 'implausible', 'duplicate', 'out_of_order', 'frame')


@dataclass
class ImuBlock:
    """``n`` samples of ``B`` runs.

    Attributes
    ----------
    t : ndarray (n,)
        Stamps [s].
    gyro, accel : ndarray (B, n, 3)
        Body rates [rad/s] and specific force [m/s^2], or their increments [rad], [m/s].
    increments : bool
    vehicle_heading : ndarray (B,) or None
        True heading at the last stamp (a model's block only).
    truth_heading : ndarray (B, n) or None
    """
    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    increments: bool = False
    vehicle_heading: np.ndarray | None = None
    truth_heading: np.ndarray | None = None

    @property
    def gimbal_angle(self) -> np.ndarray:
        return np.zeros(self.gyro.shape[0])

    @property
    def stamp(self) -> float:
        return float(self.t[-1])

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class ImuPlausibility:
    """Bounds no reading of a parked IMU can exceed: a rate of 1000 deg/s, a specific
    force of 10 g (a rotation of the schema's fastest is 500 deg/s)."""
    rate_rad_s: float = 1000.0 * np.pi / 180.0
    force_m_s2: float = 10.0 * 9.80665

    def problem(self, gyro, accel) -> str:
        w, f = np.max(np.abs(gyro)), np.max(np.abs(accel))
        if w > self.rate_rad_s:
            return f'rate {w:.3g} rad/s beyond {self.rate_rad_s:.3g}'
        if f > self.force_m_s2:
            return f'specific force {f:.3g} m/s^2 beyond {self.force_m_s2:.3g}'
        return ''


class ImuGate:
    """Check ``sensor_msgs/Imu`` readings one by one and group them into :class:`ImuBlock`.

    Rejected readings are counted by reason (:attr:`rejected`): ``nonfinite``,
    ``implausible`` (:class:`ImuPlausibility`), ``duplicate`` (a stamp again),
    ``out_of_order`` (a stamp before the previous one), ``frame`` (not ``frame_id``,
    when one is required).  Gaps (an interval over 1.5 nominal sample intervals) are
    counted in :attr:`gaps`; the estimators propagate over the real interval and restart
    beyond their ``max_gap_s``.
    """

    def __init__(self, sample_rate_hz: float, block_s: float, frame_id: str | None = None):
        self.h = 1.0 / sample_rate_hz
        self.block_s = block_s
        self.frame_id = frame_id
        self.limits = ImuPlausibility()
        self.rejected: Counter[str] = Counter()
        self.gaps = 0
        self.fed = 0
        self._t: list[np.ndarray] = []
        self._w: list = []
        self._f: list = []
        self._last: int | None = None
        self._start: float | None = None

    def offer(self, stamp_ns: int, frame_id: str, gyro, accel) -> ImuBlock | None:
        """One reading; returns a block once ``block_s`` of stamps has gathered."""
        gyro = np.asarray(gyro, float)
        accel = np.asarray(accel, float)
        if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))):
            self.rejected['nonfinite'] += 1
            return None
        if self.limits.problem(gyro, accel):
            self.rejected['implausible'] += 1
            return None
        if self.frame_id is not None and frame_id != self.frame_id:
            self.rejected['frame'] += 1
            return None
        if self._last is not None and stamp_ns == self._last:
            self.rejected['duplicate'] += 1
            return None
        if self._last is not None and stamp_ns < self._last:
            self.rejected['out_of_order'] += 1
            return None
        t = stamp_ns * 1e-9
        if self._last is not None and t - self._last * 1e-9 > 1.5 * self.h:
            self.gaps += 1
        self._last = stamp_ns
        self.fed += 1
        self._t.append(np.array([t]))
        self._w.append(gyro.reshape(1, 3))
        self._f.append(accel.reshape(1, 3))
        if self._start is None:
            self._start = t
        if t - self._start >= self.block_s - 0.5 * self.h:
            return self.flush()
        return None

    def offer_many(self, stamp_ns, frame_ok, gyro, accel) -> list[ImuBlock]:
        """Many readings at once, by the rules of :meth:`offer` and with its counts and blocks
        (tested against it): ``stamp_ns`` (n,) int, ``frame_ok`` (n,) bool (the frame matched, or
        None when no frame is required), ``gyro``, ``accel`` (n, 3).  Returns the blocks completed."""
        stamp_ns = np.asarray(stamp_ns, np.int64)
        gyro = np.asarray(gyro, float)
        accel = np.asarray(accel, float)
        if stamp_ns.size == 0:
            return []
        finite = np.isfinite(gyro).all(axis=1) & np.isfinite(accel).all(axis=1)
        lim = self.limits
        plausible = ((np.abs(np.where(finite[:, None], gyro, 0.0)).max(axis=1) <= lim.rate_rad_s)
                     & (np.abs(np.where(finite[:, None], accel, 0.0)).max(axis=1) <= lim.force_m_s2))
        self.rejected['nonfinite'] += int((~finite).sum())
        ok = finite & plausible
        self.rejected['implausible'] += int((finite & ~plausible).sum())
        if self.frame_id is not None and frame_ok is not None:
            frame_ok = np.asarray(frame_ok, bool)
            self.rejected['frame'] += int((ok & ~frame_ok).sum())
            ok &= frame_ok
        idx = np.flatnonzero(ok)
        s = stamp_ns[idx]
        # the last accepted stamp before each candidate: the running maximum (a rejected one is
        # never above it)
        before = np.maximum.accumulate(np.concatenate([[self._last if self._last is not None
                                                        else np.iinfo(np.int64).min], s]))[:-1]
        first = self._last is None
        dup = s == before
        back = s < before
        if first and s.size:
            dup[0] = back[0] = False
        self.rejected['duplicate'] += int(dup.sum())
        self.rejected['out_of_order'] += int(back.sum())
        keep = idx[~(dup | back)]
        if keep.size == 0:
            return []
        ks = stamp_ns[keep]
        t = ks * 1e-9
        prev = np.concatenate([[self._last * 1e-9 if self._last is not None else t[0]], t[:-1]])
        self.gaps += int(np.count_nonzero(t - prev > 1.5 * self.h))
        self._last = int(ks[-1])
        self.fed += int(keep.size)
        w, f = gyro[keep], accel[keep]
        blocks = []
        start = 0
        while start < t.size:
            t0 = self._start if self._start is not None else t[start]
            # the first reading at which the block is complete (sequential rule of offer)
            k = start + int(np.searchsorted(t[start:] - t0, self.block_s - 0.5 * self.h, side='left'))
            end = min(k + 1, t.size)
            self._t.append(t[start:end])
            self._w.append(w[start:end])
            self._f.append(f[start:end])
            if self._start is None:
                self._start = t0
            if k < t.size and (blk := self.flush()) is not None:
                blocks.append(blk)
            start = end
        return blocks

    def flush(self) -> ImuBlock | None:
        """The readings gathered so far as a block (None if there are none)."""
        if not self._t:
            return None
        block = ImuBlock(np.concatenate(self._t), np.concatenate(self._w)[None],
                         np.concatenate(self._f)[None])
        self._t, self._w, self._f = [], [], []
        self._start = None
        return block
