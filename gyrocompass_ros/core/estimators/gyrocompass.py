"""Analytic gyrocompassing: single (for comparison) and double, the paper's two-position method."""
from __future__ import annotations

import numpy as np

from .. import double_fit as _df
from .. import linalg as la
from ..angles import wrap_pi
from ..units import ARCMIN, DEG_PER_H, EARTH_RADIUS
from .base import UNALIGNED_SIGMA, Estimator
from .parked import GimbalWindows

_LINEAR_SIGMA = 0.2       # double: a sigma [rad] past which its linearisation is not trusted


class _WindowMean:
    """Running mean of V over a time window, per run, with its standard error."""

    def __init__(self, batch):
        self.n = 0
        self.v = np.zeros((batch, 2))
        self.v2 = np.zeros((batch, 2))

    def add(self, t, velocity):
        self.n += 1
        self.v += velocity
        self.v2 += velocity ** 2

    @property
    def mean(self):
        return self.v / max(self.n, 1)

    @property
    def sem(self):
        """Standard error of the mean (white-noise assumption)."""
        n = max(self.n, 2)
        var = np.maximum(self.v2 / n - (self.v / n) ** 2, 0.0)
        return np.sqrt(var / (n - 1))


class SingleGyrocompass(Estimator):
    """``chi = atan2(Vy, Vx)`` over a trailing window; blind to the east drift."""

    name = 'single'

    def reset(self):
        super().reset()
        self._win = []

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        dt = 0.0 if self.t0 is None else t - self.t
        self.t0 = t if self.t0 is None else self.t0
        self.t = t
        if self.position is None:
            self._track_turn(gimbal_rate, gimbal_angle)        # the position it rests in
        n = max(1, int(round(self.p.window_s / self.p.step_s)))
        moved = self._watch_motion(dt, gimbal_angle, self.position)
        if moved.any():                    # the window mixes two orientations: start it again
            self._win = []
            self._motion_restarted(moved)
        self._win.append(np.asarray(velocity, float))
        del self._win[:-n]
        if self.elapsed < self.p.position1_time_s - self.p.window_s:
            return
        v = np.mean(self._win, axis=0)
        self.platform_azimuth = np.arctan2(v[:, 1], v[:, 0])
        # the east drift is indistinguishable from heading: sigma is the drift prior's, and
        # what the window has not settled (V's change across it, against |V|)
        drift = np.arctan(self.p.drift_prior_deg_h * DEG_PER_H / self.u_N)
        trend = np.hypot(*(self._win[-1] - self._win[0]).T) / np.maximum(np.hypot(v[:, 0], v[:, 1]), 1e-30)
        full = len(self._win) >= n
        self.azimuth_sigma = np.where(full, np.minimum(np.sqrt(drift ** 2 + trend ** 2 + self.reading_var),
                                                       UNALIGNED_SIGMA), UNALIGNED_SIGMA)
        self.phase = 'position1'


class DoubleGyrocompass(Estimator):
    """Two-position (double) analytic gyrocompassing of the paper, batched.

    Position 1 lasts until the turn starts, whenever it starts; position 2 answers
    ``position2_time_s`` after the turn ends.  Each position's steady integrator output
    comes from ``p.double_estimate``:

    * ``fit`` (default): the levelling loop's known response fitted to all of the
      position's readings, swing compensated (:mod:`core.double_fit`); after the first
      answer the position-2 fit goes on refining it.  The heading refers to the
      platform's azimuth now (its swing residual from the gimbal reading).
    * ``window``: the paper's mean of ``V`` over the last ``window_s`` of each position.

    Windows are defined by time (the stamps), not by sample counts.  A turn too early
    to fill the first window, or a window holding fewer than half the samples its span
    should, gives no heading (phase ``failed``, ``failure`` says why), not a wrong one.

    The sigma is built from the physics, term by term (:meth:`sigma_terms`): the fit's
    covariance (reading noise, the Gauss-Markov drift and its change between the
    positions, the transient's uncertainty), half the indexing error (uniform), the swing
    residual (what the compensation leaves, or all of it for ``window``; none on a free
    platform, ``azimuth_free``, which sees none of the swing), the azimuth
    drift (bounded by ``e_z tau`` under the azimuth loop; on a free platform ``e_z``
    times the time since the positions' centres, for ``fit`` with the heading carried
    to now by the fit's own ``e_z`` and that estimate's error in the variance) and, for
    ``window``, the transient the fits say is left in the windows.
    """

    name = 'double'
    needs_index = True

    @classmethod
    def turn_times(cls, p) -> list[float]:
        return [p.position1_time_s]

    def reset(self):
        super().reset()
        self._recent = []              # (elapsed, V) of position 1, the last window's worth
        self.w1 = None
        self.w2 = _WindowMean(self.B)
        self.mode = self.p.double_estimate
        self.failure = ''
        self.fit1 = _df.PositionFit(self.p, self.B)
        self.fit2 = None
        self.swing = self._swing_tracker()
        # a parked vehicle: a position inside which it turned is invalid (core.estimators.parked)
        noise_var = (self.p.gimbal_noise_arcmin * ARCMIN) ** 2
        self.parked = GimbalWindows(self.p.parked_window_s, noise_var, self.B)
        self.vehicle_moved = np.zeros(self.B, bool)
        self._t_prev = None
        self._chi1 = None
        self._v1_transient = None
        self._span1 = None
        self.terms = {}

    def wants_index(self) -> bool:
        return self._schedule_wants(self.p.position1_time_s)

    def _swing_tracker(self) -> _df.SwingTracker:
        """A tracker of the platform's swing residual (none on a free platform: tau 0)."""
        return _df.SwingTracker(0.0 if self.p.azimuth_free else self.p.azimuth_stabilisation_tau_s,
                                self.p.step_s, self.B)

    def _fail(self, why: str) -> None:
        self.phase = 'failed'
        self.failure = why
        self.platform_azimuth = np.full(self.B, np.nan)
        self.azimuth_sigma = np.full(self.B, UNALIGNED_SIGMA)

    def _window_ok(self, n: int, which: str) -> bool:
        expected = self.p.window_s / self.p.step_s
        if n < 0.5 * expected:
            self._fail(f'window {which} holds {n} samples of the {expected:.0f} '
                       f'its {self.p.window_s:g} s should')
            return False
        return True

    def update(self, t, tilt, velocity, gimbal_angle, gimbal_rate):
        self.t0 = t if self.t0 is None else self.t0
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        self.t = t
        velocity = np.asarray(velocity, float)
        tilt = np.asarray(tilt, float)
        was_turning = self.first_turn_seen_s is not None and self.first_turn_ended_s is None
        self._track_turn(gimbal_rate, gimbal_angle)
        if self.turning:
            self.parked.take(t, gimbal_angle, self.position, turning=True)
        P, W = self.p.position2_time_s, self.p.window_s
        e = self.elapsed
        if self.phase == 'failed' or (self.phase == 'done' and self.mode == 'window'):
            return
        if self.first_turn_seen_s is None:                # position 1
            turn = self.swing.update(dt, gimbal_angle, self.position)
            if self._watch_parked(t, gimbal_angle, self.position, turn):
                return
            self.fit1.update(t, tilt, velocity, turn, self.swing.doubt)
            self._recent.append((e, velocity))
            while self._recent and self._recent[0][0] <= e - W + 1e-9:
                self._recent.pop(0)
            self._span1 = (0.0, e)
            self.phase = 'position1'
            return
        if self.w1 is None:                         # the turn began: freeze position 1
            self.w1 = _WindowMean(self.B)
            for te, v in self._recent:
                self.w1.add(te, v)
            if self._span1 is None or self._span1[1] < W - self.p.step_s / 2:
                self._fail(f'the turn at {e:.1f} s came before position 1 filled its {W:g} s window')
                return
            if not self._window_ok(self.w1.n, '1'):
                return
            self._v1_transient = self.w1.mean - self.fit1.steady_velocity()
        if self.first_turn_ended_s is None:
            return
        command = self.position                     # the nominal angle of position 2
        if was_turning or self.fit2 is None:         # the first sample after the turn
            self.swing = self._swing_tracker()
            self.fit2 = _df.PositionFit(self.p, self.B, previous=self.fit1)
            self.swing.update(0.0, gimbal_angle, command)
            self.fit2.update(t, tilt, velocity, None)
        else:
            turn = self.swing.update(dt, gimbal_angle, command)
            if self._watch_parked(t, gimbal_angle, command, turn):
                return
            self.fit2.update(t, tilt, velocity, turn, self.swing.doubt)
        e2 = e - self.first_turn_ended_s
        if self.phase == 'turning':
            self.phase = 'position2'
        if P - W <= e2 < P:
            self.w2.add(e, velocity)
        elif e2 >= P:
            if self.phase == 'position2':
                if not self._window_ok(self.w2.n, '2'):
                    return
                self._solve()
            elif self.mode == 'fit':
                self._solve()                       # the position-2 fit goes on refining

    def _watch_parked(self, t: float, gimbal_angle, command: float, turn) -> bool:
        """Take the sample into the parked vehicle's windows; a window that jumps beyond
        ``innovation_gate`` of what the windows so far allow says the vehicle turned inside
        the position, which invalidates it: the alignment starts again (one run, or every
        run), or those runs answer 'unknown' (a batch).  True: it started again."""
        self.parked.add_motion(turn)
        win = self.parked.take(t, gimbal_angle, command, turning=False)
        if win is None:
            return False
        jumped = self.parked.jumped(win, self.p.innovation_gate)
        self.parked.close(win, t, win.due & ~jumped)
        if not jumped.any():
            return False
        where = 'position 1' if self.first_turn_seen_s is None else 'position 2'
        if self.B == 1 or jumped.all():
            self.restarts += 1
            moved = np.degrees(np.nanmax(np.abs(win.diff)))
            self.events.append(f'restarted at t = {t:.1f} s: the vehicle turned in {where} (a window of '
                               f'gimbal readings moved {moved:.3f} deg), which invalidates it')
            self.reset()
            return True
        if (jumped & ~self.vehicle_moved).any():
            self.events.append(f'the vehicle turned in {where} at t = {t:.1f} s in {int(jumped.sum())} of '
                               f'{self.B} runs: their heading is published as unknown')
        self.vehicle_moved |= jumped
        return False

    # ------------------------------------------------------------------ the answer
    def _age(self) -> float:
        """Time since the centre of what the estimate averages (the two windows, or the two fits) [s]."""
        if self.mode == 'window':
            half = self.p.window_s / 2
            centre = 0.5 * ((self.first_turn_seen_s - half)
                            + (self.first_turn_ended_s + self.p.position2_time_s - half))
        else:
            centre = 0.5 * (self.first_turn_seen_s / 2 + (self.first_turn_ended_s + self.elapsed) / 2)
        return max(self.elapsed - centre, 0.0)

    def _azimuth_drift_sigma(self) -> float:
        """The azimuth drift's effect: under the loop at most ``e_z tau``; free, ``e_z`` times the age."""
        ez = self.p.azimuth_drift_deg_h * DEG_PER_H
        if not self.p.azimuth_free:
            return ez * self.p.azimuth_stabilisation_tau_s
        return ez * self._age()

    def _solve(self):
        R = EARTH_RADIUS
        f1, f2, Cd = self.fit2.forcings()
        chi_fit, var_fit = _df.heading_from_forcing(f1, f2, Cd)
        fsum, Cs = self.fit2.forcing_sum()
        index = self.index_sigma
        azd = self._azimuth_drift_sigma()
        azd_var = azd ** 2                   # what the azimuth drift adds to the variance
        # a free platform sees none of the vehicle swing: no residual to compensate or leak
        tau_loop = not self.p.azimuth_free
        if self.mode == 'fit':
            chi1, var = chi_fit, var_fit
            swing = (np.sqrt(self.swing.leakage() ** 2 + self.swing.unseen_var) if tau_loop
                     else np.zeros(self.B))
            now = self.swing.residual if tau_loop else 0.0
            drift, dvar = fsum, np.diagonal(Cs, axis1=-2, axis2=-1)
            self.terms = {'fit': np.sqrt(var_fit)}
            if not tau_loop:
                # a free platform has turned at e_z since the fits' centre: by the fit's own
                # e_z, whose error (jointly with the forcings') is in the heading's variance
                age = self._age()
                ez, J, C = self.fit2.heading_drift_cov(f1, f2)
                now = -age * ez
                J[:, 2] = -age
                var = la.quadratic(J, C)
                azd, azd_var = age * np.sqrt(C[:, 2, 2]), 0.0
        else:
            v1, v2 = self.w1.mean, self.w2.mean
            chi1 = np.arctan2(v1[:, 1] - v2[:, 1], v1[:, 0] - v2[:, 0])
            # the transient the fits say is left in the windows, and the fits' own doubt
            b2 = v2 - self.fit2.steady_velocity()
            self._v1_transient = v1 - self.fit2.steady_velocity(f1)     # f1 refined across the turn
            Jv = _df.velocity_heading_jacobian(v1, v2)
            db = self._v1_transient - b2
            # the part along 2u moves the heading too once it is large (atan2 is not linear)
            transient = np.maximum(np.abs(np.sum(Jv * db, axis=1)),
                                   np.sum(db ** 2, axis=1)
                                   / np.maximum(np.sum((v1 - v2) ** 2, axis=1), 1e-30))
            sem = np.hypot(self.w1.sem, self.w2.sem)
            noise = np.sqrt(np.sum((Jv * sem) ** 2, axis=1))
            var = transient ** 2 + var_fit + noise ** 2
            swing = np.sqrt(self.swing.mean_square) if tau_loop else np.zeros(self.B)
            now = 0.0
            drift = np.stack([(v1[:, 1] + v2[:, 1]) / (2 * R), -(v1[:, 0] + v2[:, 0]) / (2 * R)], axis=1)
            left = self._v1_transient + b2            # the transient left in the two windows
            dvar = (np.diagonal(Cs, axis1=-2, axis2=-1)
                    + (np.stack([left[:, 1], left[:, 0]], axis=1) / (2 * R)) ** 2)
            self.terms = {'transient': transient, 'fit': np.sqrt(var_fit), 'noise': noise}
        self.terms.update(index=np.full(self.B, index), swing=swing,
                          azimuth_drift=np.broadcast_to(azd, (self.B,)).copy())
        self.platform_azimuth = wrap_pi(chi1 + np.pi + now)          # now in position 2
        self.drift = drift
        sigma = np.sqrt(var + index ** 2 + swing ** 2 + azd_var + self.reading_var)
        # the linearised sigma holds only while the doubt is small beside 2u: past a fifth
        # of it (a window still full of transient, a fit not yet converged) the heading is
        # published as unknown rather than with a confident sigma
        self.azimuth_sigma = np.where(np.isfinite(sigma) & (sigma < _LINEAR_SIGMA), sigma, UNALIGNED_SIGMA)
        # f2 - f1 = 2 u: its magnitude checks the latitude
        d = f2 - f1
        r = np.maximum(np.sqrt(np.sum(d ** 2, axis=1)), 1e-30)
        g = d / r[:, None] / 2.0
        var_m = la.quadratic(g, Cd)
        wrong = self._check_earth_rate(r / 2.0, var_m)
        self.azimuth_sigma = np.where(wrong | self.vehicle_moved, UNALIGNED_SIGMA, self.azimuth_sigma)
        self.drift_sigma = np.sqrt(np.broadcast_to(dvar, (self.B, 2)))
        self._mark_aligned()
        self.phase = 'done'

    def sigma_terms(self) -> dict:
        """The heading sigma's terms [rad], (B,) each, as of the last answer."""
        return dict(self.terms)
