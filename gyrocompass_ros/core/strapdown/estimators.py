"""The strapdown estimators: coarse alignment, then the gyros alone or the fine Kalman filter.

Both run the same pipeline over blocks of IMU samples (:class:`~.imu.ImuBlock`), stepped
by their stamps:

1. the high-rate integration (:mod:`.integrate`: coning and sculling), accumulated over
   filter intervals of ``filter_step_s``;
2. the coarse alignment in the inertial frame (:mod:`.coarse`) over the rest intervals of
   the first ``coarse_time_s`` (it ends early at the first rotation); its heading is
   published once 10 s are in, with its own sigma;
3. from then on the fine filter's model (:mod:`.fine`), started from the coarse errors
   as its prior (correlated with the biases that cause them):
   ``strapdown_coarse`` only propagates it (the gyros keep the attitude; sigma grows as
   the model says), ``strapdown_kalman`` also takes a zero-velocity measurement every
   interval, gated, and feeds the estimate back (attitude, velocity, biases).

The rotations are found from the gyros (an interval whose mean rotation rate exceeds
``rotation_detect_deg_s``): nothing is commanded.  Integrity as the platform's filters
(DESIGN.md §7): every interval is propagated over its real length from the stamps; each
measurement is gated (``core.kalman_batch.update_gated``, a run of three rejections is
used anyway); the normalised innovations over ``monitor_window_s`` are checked against
their chi-square bound (the platform filter's monitor kernel), and while they fail the
sigma is inflated and the estimator is not aligned; a gap over ``max_gap_s``, a
non-finite estimate or (one run) an inconsistency lasting ``monitor_restart_s`` restarts
the alignment from the next sample, with the reason in ``events``.  In a batch the runs
share one schedule, so a restart restarts them all; an inconsistent run of a batch keeps
its inflated sigma instead.

The estimators implement the platform's :class:`~gyrocompass_ros.core.estimators.base.Estimator`
interface (``platform_azimuth`` is the vehicle heading: a strapdown IMU has no gimbal), so
``core.procedure.drive`` feeds them (``update_sample``) and the Monte Carlo study runs them.
"""
from __future__ import annotations

from collections import Counter

import numpy as np

from .. import kalman_batch as kb
from ..estimators.base import UNALIGNED_SIGMA, Estimator
from ..estimators.kalman import _monitor_kernel, _monitor_kernel_py, _nis_bound
from ..units import DEG
from .coarse import CoarseAlignment
from .fine import BA, BG, GM, N_MEAS, PSI, V, FineModel
from .imu import ImuBlock
from .integrate import Integrator, mm3, mt3, mv3
from .params import StrapdownAlignmentParams, mount_matrix
from .rotations import heading, heading_gradient, rotvec_to_dcm

COARSE_MIN_S = 10.0          # the coarse heading is published from then on
DIFFUSE_RAD = 0.3            # the fine filter's start: tilt and heading unknown within (1 sigma)
RELINEARISE_AFTER_S = 20.0   # after the first rotation ends, the filter is run again from the start
RELINEARISE = 2
MAX_LINEAR_SIGMA = 20.0 * DEG   # a heading sigma beyond: not Gaussian any more, no information claimed
MAX_BIAS_RATIO = 0.5         # sigma(gyro bias) / (Omega cos lat) beyond: the filter cannot linearise


class InnovationMonitor:
    """Normalised innovations squared over a sliding window against their chi-square bound
    (the arithmetic of the platform filter's ``KalmanEstimator._monitor``, its compiled kernel)."""
    CONFIDENCE = 0.999

    def __init__(self, window: int, batch: int, dof_per_step: int):
        self.window, self.B, self.m = max(2, window), batch, dof_per_step
        self.nis = np.zeros((self.window, batch))
        self.rej = np.zeros((self.window, batch))
        self.n = 0
        self.inconsistent = np.zeros(batch, bool)
        self.bad_since = np.full(batch, np.nan)
        self.inflation = np.ones(batch)

    def add(self, nis, rejected, t: float) -> None:
        k = self.n % self.window
        self.nis[k], self.rej[k] = nis, rejected
        self.n += 1
        n = min(self.n, self.window)
        if n < self.window // 2:
            return
        dof = self.m * n
        bad, since, infl = np.empty(self.B, bool), np.empty(self.B), np.empty(self.B)
        kernel = _monitor_kernel if _monitor_kernel is not None else _monitor_kernel_py
        kernel(self.nis, self.rej, float(dof), _nis_bound(self.CONFIDENCE, dof), t, self.inconsistent,
               self.bad_since, bad, since, infl)
        self.inconsistent, self.bad_since, self.inflation = bad, since, infl


class StrapdownEstimator(Estimator):
    """Coarse alignment, then the fine model: propagated only (``measure=False``,
    ``strapdown_coarse``) or with zero-velocity updates (``strapdown_kalman``).

    Attributes (besides the :class:`Estimator` interface's)
    ----------
    x_prior, y, S, nis : the last update's (filterpy's names)
    rejected : Counter of rejected measurements by reason
    rotations : int, rotations seen; ``rotating`` : bool
    C_nb : ndarray (B, 3, 3), the attitude at the last interval's end (nan before the coarse one)
    gyro_bias, accel_bias : ndarray (B, 3), the estimates (body) [rad/s], [m/s^2]
    """
    _MAX_REJECTED_IN_ROW = 3

    def __init__(self, p: StrapdownAlignmentParams, batch: int = 1, measure: bool = True):
        self.p = p
        self.B = batch
        self.measure = measure
        self.name = 'strapdown_kalman' if measure else 'strapdown_coarse'
        self.model = FineModel(p)
        g = self.model.grade
        # a heading error psi maps the gyro bias wrongly by psi |b|: relative to the Earth rate's
        # horizontal component that is a heading error of psi sigma_b / (Omega cos lat)
        self.bias_ratio = float(np.hypot(g['gyro_bias'], g['gm_sigma'])
                                / (np.linalg.norm(self.model.w_ie[:2]) + 1e-300))
        self.C_bv = mount_matrix(p).T
        self.R = self.model.measurement_noise()
        self.window = max(2, int(round(p.monitor_window_s / p.filter_step_s)))
        self.rejected = Counter()
        self.events: list[str] = []
        self.restarts = 0
        self.time_aligned = None
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        Estimator.reset(self)
        B = self.B
        self.phase = 'coarse'
        self.integ = Integrator(B)
        self.coarse = CoarseAlignment(self.p, B)
        self.C_i0b0 = None
        self.C_nb = np.full((B, 3, 3), np.nan)
        self.v = np.zeros((B, 3))
        self.P = None
        self.bg = np.zeros((B, 3))
        self.gm = np.zeros((B, 3))
        self.ba = np.zeros((B, 3))
        self._C_start = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
        self._stored = []                      # the intervals since the start, until re-linearised
        self._coarse_now = None                # the coarse solution so far (C_i0b0)
        self._keep = True
        self.rotating_ended = None             # elapsed end of the first rotation
        self.relinearised = 0                  # replays after the first rotation
        self.lin_sigma = np.full(B, UNALIGNED_SIGMA)   # sigma of the heading the filter is linearised about
        self.x = np.zeros((B, self.model.n))
        self._boundary = self.p.filter_step_s
        self._interval_t0 = 0.0
        self.rotating = False
        self.rotations = 0
        self.x_prior = None
        self.y = np.full((B, N_MEAS), np.nan)
        self.S = np.full((B, N_MEAS), np.nan)
        self.nis = np.full(B, np.nan)
        self._rejected_in_row = np.zeros((B, N_MEAS), int)
        self.monitor = InnovationMonitor(self.window, B, N_MEAS)

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.bg + self.gm

    @property
    def accel_bias(self) -> np.ndarray:
        return self.ba.copy()

    def wants_index(self) -> bool:
        return False                           # the rotations are the vehicle's or the turntable's

    def update(self, *args, **kwargs):
        raise TypeError('a strapdown estimator takes IMU blocks: update_sample(ImuBlock)')

    def _restart(self, reason: str) -> None:
        self.restarts += 1
        self.events.append(f'restarted at t = {self.t:.3f} s: {reason}')
        self.reset()

    # ------------------------------------------------------------------ input
    def update_sample(self, blk: ImuBlock) -> None:
        """Take a block of samples (their stamps set every interval's length)."""
        t = np.asarray(blk.t, float)
        start = 0
        while start < t.size:
            prev = self.integ.t_prev
            stamps = t[start:] if prev is None else np.concatenate([[prev], t[start:]])
            dts = np.diff(stamps)
            if np.any(dts <= 0.0):
                raise ValueError(f'IMU stamps must increase (at {t[start:][np.argmax(dts <= 0)]:.6f} s)')
            gap = np.flatnonzero(dts > self.p.max_gap_s)
            if gap.size:
                k = int(gap[0]) + (0 if prev is not None else 1)
                if k > 0:
                    cut = slice(start, start + k)
                    self._take(t[cut], blk.gyro[:, cut], blk.accel[:, cut], blk.increments)
                self.t = float(t[start + k])
                self._restart(f'a gap of {dts[gap[0]]:.3f} s in the IMU samples (max_gap_s = '
                              f'{self.p.max_gap_s:g} s)')
                start += k
                continue
            self._take(t[start:], blk.gyro[:, start:], blk.accel[:, start:], blk.increments)
            break
        if self.t0 is None:
            return
        if self.P is not None:                               # the estimate at the block's last sample
            self._publish(self.integ.attitude(), self.elapsed)
        elif self._coarse_now is not None:
            C_nb = mm3(mm3(self.coarse.frame(self.elapsed).T[None], self._coarse_now), self.integ.attitude())
            self.C_nb = C_nb
            self.platform_azimuth = heading(mm3(C_nb, self.C_bv[None]))

    def _take(self, t, gyro, accel, increments) -> None:
        """Samples without a gap, cut at the filter intervals' ends."""
        h = 0.5 / self.p.sample_rate_hz
        while t.size:
            if self.t0 is None:          # the start, or a restart inside the samples taken so far
                self.t0 = float(t[0])
            e = t - self.t0
            k = int(np.searchsorted(e, self._boundary - h, side='left')) + 1   # samples up to the boundary
            k = min(k, t.size)
            self.integ.take(t[:k], gyro[:, :k], accel[:, :k], increments)
            self.t = float(t[k - 1])
            if self.elapsed >= self._boundary - h and self.integ.T > 0.0:
                self._interval(self._interval_t0, self.elapsed)
                self._interval_t0 = self.elapsed
                self._boundary = self.elapsed + self.p.filter_step_s
            t, gyro, accel = t[k:], gyro[:, k:], accel[:, k:]

    # ------------------------------------------------------------------ one interval
    def _interval(self, e0: float, e1: float) -> None:
        integ = self.integ
        T, dV, Cint = integ.T, integ.dV.copy(), integ.Cint.copy()
        C_end = integ.attitude()
        integ.clear()
        angle = _vertical_angle(self._C_start, C_end, dV)
        self._C_start = C_end
        rot = angle / T > self.p.rotation_detect_deg_s * DEG
        rotating = bool(np.mean(rot) > 0.5)
        if rotating and not self.rotating:
            self.rotations += 1
        self.rotating = rotating
        used = (self.integ.bg.copy(), self.integ.ba.copy())      # what this interval's samples lost
        if self._keep:
            self._stored.append((T, e0, e1, dV, Cint, C_end, angle * rot) + used)
        if not rotating and self.rotating_ended is None and self.rotations:
            self.rotating_ended = e0
        if self.phase == 'coarse':
            if not rotating and e1 < self.p.coarse_time_s:
                self.coarse.add(e0, e1, dV)
                if self.coarse.span >= COARSE_MIN_S:
                    self._publish_coarse(C_end, e1)
                return
            if not rotating:
                self.coarse.add(e0, e1, dV)
            if self.coarse.span < COARSE_MIN_S:           # rotating from the start: try again after it
                self.coarse = CoarseAlignment(self.p, self.B)
                return
            self._start_fine(e0 if rotating else e1)
            return
        self._step(T, e0, e1, dV, Cint, C_end, angle * rot)
        if (self._keep and self.measure and self.rotating_ended is not None and self.t0 is not None
                and e1 >= self.rotating_ended + RELINEARISE_AFTER_S):
            self._relinearise()

    def _start_fine(self, t_c: float) -> None:
        """The coarse solution becomes the estimate, at elapsed ``t_c``, and the fine model starts.

        ``strapdown_coarse``: its errors (correlated with the biases that cause them) are the
        prior, and the model is propagated from ``t_c`` on.  ``strapdown_kalman``: the filter
        runs from the first sample over the intervals kept so far, linearised about the coarse
        attitude (feed-forward: the error state accumulates, the kept increments stay valid),
        from a diffuse start (tilt and heading within ``DIFFUSE_RAD``), as the optimal filter
        of ``core.strapdown.limit`` does; then the estimate takes the errors and the filter goes
        on in feedback form.  The interval in progress (a rotation, if it ended the window) is
        among those kept.
        """
        self.C_i0b0, tbar = self.coarse.solve()
        self.lin_sigma = self.azimuth_sigma.copy()          # the coarse heading's (published) sigma
        self.v = np.zeros((self.B, 3))
        stored, self._stored = self._stored, []
        if not self.measure:
            C_b0b = self._C_start if t_c < self.elapsed - 1e-9 else self.integ.attitude()
            C_nb = self._attitude(C_b0b, t_c)
            Lg, La, noise = self.coarse.prior(C_nb, t_c, tbar)
            self.P = self.model.prior(Lg, La, noise)
            self.phase = 'propagating'
            for iv in stored:
                if iv[1] >= t_c - 1e-9:
                    self._step(*iv[:7])
            return
        self.phase = 'fine'
        self._stored = stored
        self._replay()

    def _replay(self) -> None:
        """The filter from the first sample over the kept intervals, linearised about the
        estimate's attitude now (feed-forward: the kept increments were integrated with the
        biases the integrator used then, whose changes shift the bias states by known
        amounts), then the estimate takes the errors."""
        self.P = self.model.diffuse_prior(self.B, DIFFUSE_RAD)
        self.x = np.zeros((self.B, self.model.n))
        self.v = np.zeros((self.B, 3))
        self.monitor = InnovationMonitor(self.window, self.B, N_MEAS)
        self._rejected_in_row[:] = 0
        ug_prev = ua_prev = None
        for iv in self._stored:
            ug, ua = iv[7], iv[8]
            if ug_prev is not None:
                self.x[:, BG] -= ug - ug_prev
                self.x[:, BA] -= ua - ua_prev
            ug_prev, ua_prev = ug, ua
            self._step(*iv[:7], feedback=False)
            if self.t0 is None:
                return
        self.bg = ug_prev - self.gm
        self.ba = ua_prev.copy()
        self._feedback(self._stored[-1][2])

    def _relinearise(self) -> None:
        """After the first rotation the heading is known far better than the coarse attitude the
        filter started from: run it again from the first sample about the estimate now (the
        products of a degrees-large heading error and the biases are gone), ``RELINEARISE``
        times (a fixed count: a run's numbers do not depend on the other runs of its batch)."""
        for _ in range(RELINEARISE):
            self.lin_sigma = self.azimuth_sigma.copy()
            self._replay()
            if self.t0 is None:
                return
            self.relinearised += 1
            self._publish(self._C_start, self.elapsed_interval)
        self._keep = False
        self._stored = []

    def _heading_now(self) -> np.ndarray:
        return heading(mm3(self._attitude(self._C_start, self.elapsed_interval), self.C_bv[None]))

    @property
    def elapsed_interval(self) -> float:
        """Elapsed time of the last interval's end."""
        return self._interval_t0 if not self._stored else self._stored[-1][2]

    def _attitude(self, C_b0b, t: float) -> np.ndarray:
        """``C_nb`` at elapsed ``t`` from ``C_b0b`` there: ``C_ni0(t) C_i0b0 C_b0b``."""
        Cni0 = self.coarse.frame(t).T
        return mm3(mm3(Cni0[None], self.C_i0b0), C_b0b)

    def _step(self, T, e0, e1, dV, Cint, C_end, rotation, feedback: bool = True) -> None:
        """Propagate the nominal and the covariance over the interval; with ``measure``, update
        (and, with ``feedback``, correct the estimate by the errors found)."""
        Cn_b0 = mm3(self.coarse.frame(0.5 * (e0 + e1)).T[None], self.C_i0b0)
        dVn = mv3(Cn_b0, dV)
        g_n = np.array([0.0, 0.0, self.model.g])
        cor = -2.0 * np.cross(self.model.w_ie, self.v) * T
        self.v = self.v + dVn + g_n * T + cor
        # the parked IMU's specific force is -g: the computed one carries the attitude error,
        # whose product with the heading error the filter would take for information
        f_n = np.broadcast_to(-g_n, (self.B, 3))
        F, Q = self.model.transition(T, f_n, mm3(Cn_b0, Cint) / T, rotation)
        self.x, self.P = kb.predict_each(self.x, self.P, F, {}, Q)
        self.gm *= np.exp(-T / self.model.grade['gm_tau'])
        if self.measure:
            self._update(e1)
            if self.t0 is None or not feedback:
                return
            self._feedback(e1)
        self.integ.bg = self.bg + self.gm
        self.integ.ba = self.ba.copy()

    def _update(self, e1: float) -> None:
        self.x_prior = self.x
        z = self.model.measurement(self.v)
        force = self._rejected_in_row >= self._MAX_REJECTED_IN_ROW
        self.x, self.P, self.y, self.S, accepted, finite = kb.update_gated(
            self.x, self.P, z, self.R, self.p.innovation_gate, force, with_finite=True)
        rejected = ~accepted
        self._rejected_in_row = np.where(rejected, self._rejected_in_row + 1, 0)
        self.rejected['innovation'] += int(rejected.sum())
        self.nis = np.sum(np.minimum(self.y ** 2 / self.S, self.p.innovation_gate ** 2), axis=1)
        self.monitor.add(self.nis, rejected.sum(axis=1), self.t)
        if not finite.all():
            self._restart('the estimate is not finite')
            return
        stuck = self.monitor.inconsistent & (self.t - self.monitor.bad_since >= self.p.monitor_restart_s)
        if self.B == 1 and stuck.any():
            self._restart(f'innovations inconsistent for {self.p.monitor_restart_s:g} s')

    def _feedback(self, e1: float) -> None:
        """The estimate takes the errors found (at elapsed ``e1``); the error state is zero again."""
        x = self.x
        self.v = self.v - x[:, V]
        Ri0n = self.coarse.frame(e1)
        corr = mm3(mm3(Ri0n[None], rotvec_to_dcm(x[:, PSI])), Ri0n.T[None])
        self.C_i0b0 = _orthonormal(mm3(corr, self.C_i0b0))
        self.bg = self.bg + x[:, BG]
        self.ba = self.ba + x[:, BA]
        self.gm = self.gm + x[:, GM]
        self.x = np.zeros_like(x)
        self.integ.bg = self.bg + self.gm
        self.integ.ba = self.ba.copy()

    # ------------------------------------------------------------------ output
    def _sigma(self, C_nv, P_psi, inflation=1.0, lin=None) -> np.ndarray:
        """The heading sigma ``sqrt(J P J^T)``, inflated by the monitor, with the linearisation's
        second-order error ``bias_ratio * lin`` (``lin``: the sigma of the heading the filter is
        linearised about) added; no information (``UNALIGNED_SIGMA``) where it is not linear."""
        J = heading_gradient(C_nv)
        var = 0.0                                   # J P J^T, summed in a fixed order
        for i in range(3):
            row = 0.0
            for j in range(3):
                row = row + P_psi[:, i, j] * J[:, j]
            var = var + J[:, i] * row
        sigma = np.sqrt(np.maximum(var, 0.0)) * inflation
        if lin is not None:
            second = self.bias_ratio * lin
            sigma = np.hypot(sigma, second)
            # linearised far from the truth (the coarse heading): claim no better than that point
            sigma = np.where(second > sigma / 3.0, np.maximum(sigma, lin), sigma)
        if self.bias_ratio > MAX_BIAS_RATIO:
            sigma = np.full_like(sigma, UNALIGNED_SIGMA)
        return np.where(sigma > MAX_LINEAR_SIGMA, UNALIGNED_SIGMA, np.minimum(sigma, UNALIGNED_SIGMA))

    def _publish_coarse(self, C_b0b, e1: float) -> None:
        """The coarse heading so far (window still open) and its sigma."""
        C_i0b0, tbar = self.coarse.solve()
        self._coarse_now = C_i0b0
        C_nb = mm3(mm3(self.coarse.frame(e1).T[None], C_i0b0), C_b0b)
        Lg, La, noise = self.coarse.prior(C_nb, e1, tbar)
        P = self.model.prior(Lg, La, noise)
        C_nv = mm3(C_nb, self.C_bv[None])
        self.C_nb = C_nb
        self.platform_azimuth = heading(C_nv)
        self.azimuth_sigma = self._sigma(C_nv, P[:, PSI, PSI])

    def _publish(self, C_b0b, e1: float) -> None:
        C_nb = self._attitude(C_b0b, e1)
        C_nv = mm3(C_nb, self.C_bv[None])
        self.C_nb = C_nb
        self.platform_azimuth = heading(C_nv)
        # linearised about the coarse attitude until the replay after the first rotation, then
        # about the estimate itself (its own sigma)
        lin = self.lin_sigma if self._keep else None
        inflation = self.monitor.inflation * (1.0 if self._keep else np.sqrt(1.0 + self.bias_ratio ** 2))
        self.azimuth_sigma = self._sigma(C_nv, self.P[:, PSI, PSI], inflation,
                                         lin if self.measure else None)
        self.drift = self.gyro_bias[:, :2].copy()
        self.drift_sigma = np.sqrt(self.P[:, BG, BG].diagonal(axis1=1, axis2=2)[:, :2]
                                   + self.P[:, GM, GM].diagonal(axis1=1, axis2=2)[:, :2])
        if self.elapsed <= self.p.duration_s and not self.monitor.inconsistent.any():
            self._mark_aligned()

    @property
    def inconsistent(self) -> np.ndarray:
        return self.monitor.inconsistent


def _vertical_angle(C0, C1, dV) -> np.ndarray:
    """The rotation about the vertical from ``C0`` to ``C1`` (b0 frame, (B, 3, 3)) [rad] (B,):
    the relative rotation's angle times its axis's share of the up direction, which is the
    specific force's (``dV``, b0 frame), so the sway in roll and pitch does not count."""
    rel = mm3(mt3(C0), C1)
    angle = np.arccos(np.clip((rel[:, 0, 0] + rel[:, 1, 1] + rel[:, 2, 2] - 1.0) / 2.0, -1.0, 1.0))
    r = np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]],
                 axis=1)
    up = dV                                            # the specific force's direction, b0 frame
    rn = np.sqrt(r[:, 0] ** 2 + r[:, 1] ** 2 + r[:, 2] ** 2)
    un = np.sqrt(up[:, 0] ** 2 + up[:, 1] ** 2 + up[:, 2] ** 2)
    # the axis in b0: the relative rotation's axis r is in C0's frame, so rotate it by C0
    axis = mv3(C0, r / np.where(rn > 0, rn, 1.0)[:, None])
    dot = axis[:, 0] * up[:, 0] + axis[:, 1] * up[:, 1] + axis[:, 2] * up[:, 2]
    share = np.abs(dot) / np.where(un > 0, un, 1.0)
    return angle * share


def _orthonormal(C) -> np.ndarray:
    """Back to rotations after a small error (a Newton-Schulz step, ``C (3 I - C^T C) / 2``)."""
    return 0.5 * mm3(C, 3.0 * np.eye(3)[None] - mm3(mt3(C), C))


def make_strapdown(p: StrapdownAlignmentParams, batch: int = 1,
                   method: str | None = None) -> StrapdownEstimator:
    """The estimator of ``method`` (default ``p.method``)."""
    method = method or p.method
    if method not in ('strapdown_coarse', 'strapdown_kalman'):
        raise ValueError(f"unknown strapdown method '{method}'")
    return StrapdownEstimator(p, batch, measure=(method == 'strapdown_kalman'))
