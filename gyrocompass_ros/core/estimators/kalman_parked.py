"""The parked model: the turning model, with the vehicle's heading constant.

Gyrocompassing assumes a stationary base.  The hold loop keeps the platform on the
vehicle through the angle sensor, so the gimbal reading is the platform's azimuth less
the vehicle's heading (and the sensor's error): ``g = chi - psi - delta``.  The turning
model follows the platform's azimuth from the loop's known motion less the unknown
azimuth drift ``e_z``, which walks it; a parked vehicle (``psi`` constant, its swing
zero-mean) bounds that walk, because the low-frequency part of ``g`` then observes the
platform's azimuth.  That is what double gyrocompassing uses implicitly.

The model adds one state, the vehicle's mean heading ``psi`` (prior: any; a random walk
of ``vehicle_wander_deg_rt_h``, 0 when parked), and one measurement per window of
``parked_window_s`` at rest:

* the mean over the window of the readings brought forward to its end by the loop's known
  motion, ``m = mean_k (g_k + Lambda_e - Lambda_k)``, relates the state at the window's end:
  ``m = chi_e + e_z (t_e - tbar) - delta - psi - swing_mean + noise``.  The mean is
  weighted by a triangular taper over the window, which leaves of a swing much faster than
  the window a residual of ~ ``(period / window)^2`` of its amplitude, not ``period / window``;
* its noise is the swing's residual in a window mean, which depends on the swing's period
  and amplitude, neither of which the alignment is told.  It is measured: consecutive
  window means differ by the known motion and ``e_z`` times the window, plus the
  difference of their residuals, so half the variance of those differences (about their
  mean) is the residual's variance.  It is used with its 95 % upper confidence bound for
  the number of differences seen, and until there are two, a window's mean counts as one
  reading (the variance of the readings in it): no averaging credit is taken on trust.
  A swing slower than the window shows up in the differences, and the measurement then
  carries little;
* across a turn the vehicle's heading is the same, up to what the model of the turn is
  good for (:data:`TURN_FIDELITY`, added to its variance at each turn);
* a window whose innovation exceeds ``innovation_gate`` of its sigmas says the vehicle is
  not parked (it turned, or drives off): the run restarts.  Headings published meanwhile
  are the platform's azimuth less the current reading, which follows the vehicle.
"""
from __future__ import annotations

import numpy as np
from scipy.special import gammaincinv

from .. import kalman_model as km
from ..angles import wrap_pi
from ..kalman_model import I_DELTA, I_EZ, I_PSI, N_PARKED
from ..linalg import rows
from ..params import AlignmentParams
from ..units import ARCMIN, DEG
from .base import MODEL_HEADING_SIGMA, TurnStep
from .kalman_turning import TurningModel

_CONFIDENCE = 0.95       # the residual's variance is used at this upper confidence bound
READY_SIGMA = 0.5 * DEG  # a window measures once the platform azimuth is known to this (atan2 linear)
# what the model of a 180 deg turn is good for in the platform's azimuth (its linearised
# rotation of a tilted, levelling platform): the windows of the position left and of the new
# one are tied by the vehicle's heading to within this
TURN_FIDELITY = 0.01 * DEG


def _variance_bound(dof: np.ndarray) -> np.ndarray:
    """Factor of a sample variance with ``dof`` degrees of freedom to its upper bound at
    :data:`_CONFIDENCE`: ``dof / chi2.ppf(1 - confidence, dof)``."""
    dof = np.maximum(dof, 1)
    return dof / (2.0 * gammaincinv(dof / 2.0, 1.0 - _CONFIDENCE))


class ParkedModel(TurningModel):
    """The turning model on a parked vehicle: 16 states, the window measurement (module docstring)."""

    name = 'kalman_two_position'
    n = N_PARKED

    def __init__(self, p: AlignmentParams, batch: int = 1):
        self.window_s = p.parked_window_s
        self._noise_var = (p.gimbal_noise_arcmin * ARCMIN) ** 2
        super().__init__(p, batch)

    def reset(self) -> None:
        super().reset()
        B = self.B
        self.motion_step = np.zeros(B)
        self._open(np.ones(B, bool), t=np.nan)
        self._has_prev = np.zeros(B, bool)
        self._prev = np.zeros(B)                 # the previous window's mean
        self._k = np.zeros(B)                    # differences of consecutive window means seen
        self._sd = np.zeros(B)                   # ... their sum
        self._sd2 = np.zeros(B)                  # ... their sum of squares
        self.window_sigma = np.full(B, np.nan)   # the last window measurement's noise [rad]
        self.windows = np.zeros(B, int)          # window measurements taken

    def restart_runs(self, runs) -> None:
        """Runs ``runs`` start again: their windows and residual statistics too."""
        self._open(runs, t=np.nan)
        for a in (self._has_prev, self._k, self._sd, self._sd2):
            a[runs] = 0
        self.windows[runs] = 0

    def _open(self, runs, t) -> None:
        """Begin a new window for ``runs`` at time ``t`` (nan: at their next sample)."""
        if not hasattr(self, '_n'):
            B = self.B
            self._t0, self._n, self._n2 = np.full(B, np.nan), np.zeros(B), np.zeros(B)
            self._st, self._sc, self._sc2, self._lam = np.zeros(B), np.zeros(B), np.zeros(B), np.zeros(B)
        self._t0 = np.where(runs, t, self._t0)
        for a in (self._n, self._n2, self._st, self._sc, self._sc2, self._lam):
            a[runs] = 0.0

    def predict(self, x, P, dt: float, step: TurnStep, motion):
        x, P = super().predict(x, P, dt, step, motion)
        self._lam += self.motion_step
        if step.started:
            P[:, I_PSI, I_PSI] += TURN_FIDELITY ** 2
        return x, P

    def after_update(self, x, P, t: float, gimbal, command: float, turning: bool):
        """Take this sample into the window; at a window's end, its measurement.

        Returns ``x, P`` and the runs whose window contradicts a parked vehicle (bool (B,)).
        """
        B = self.B
        moved = np.zeros(B, bool)
        if turning:                              # a turn: the windows start again after it
            self._open(np.ones(B, bool), t=np.nan)
            self._has_prev[:] = False
            return x, P, moved
        start = np.isnan(self._t0)
        if start.any():                          # this sample is the reference of a new window
            self._open(start, t=t)
            return x, P, moved
        c = wrap_pi(np.asarray(gimbal, float) - command) - self._lam
        # a triangular taper over the window: a swing much faster than the window leaves a
        # residual of ~ (period / window)^2 of its amplitude in the mean (a flat one: ~ period / window)
        w = np.clip(1.0 - np.abs(2.0 * (t - self._t0) / self.window_s - 1.0), 0.0, 1.0)
        self._n += w
        self._n2 += w * w
        self._st += w * t
        self._sc += w * c
        self._sc2 += w * c * c
        due = (t - self._t0 >= self.window_s - 1e-9) & (self._n2 > 0.0)
        if not due.any():
            return x, P, moved
        x, P, moved = self._window(x, P, t, command, due)
        self._open(due, t=t)
        return x, P, moved

    def _window(self, x, P, t: float, command: float, due):
        """The window measurement of the runs ``due``, at the window's end ``t``."""
        n = np.maximum(self._n, 1e-300)                           # the weights' sum
        mean = self._sc / n + self._lam                            # brought forward to t (rel. command)
        tbar = self._st / n
        within = np.maximum(self._sc2 / n - (self._sc / n) ** 2, 0.0)
        # the residual's variance: from the differences of consecutive window means, at its
        # upper confidence bound; with fewer than two, a window's mean counts as one reading
        k = self._k
        spread = self._sd2 - self._sd ** 2 / np.maximum(k, 1.0)
        var_d = np.where(k >= 2, spread / np.maximum(k - 1.0, 1.0), 0.0)
        measured = 0.5 * var_d * _variance_bound(k - 1.0)
        r = np.where(k >= 2, measured, within + self._noise_var)
        n_eff = n ** 2 / np.maximum(self._n2, 1e-300)              # independent readings the taper averages
        r = np.maximum(r, self._noise_var / np.maximum(n_eff, 1.0) + MODEL_HEADING_SIGMA ** 2)
        # the measurement of the state at t
        u_xi, u_eta = x[:, km.I_U_XI], x[:, km.I_U_ETA]
        r2 = np.maximum(u_xi ** 2 + u_eta ** 2, 1e-30)
        lead = t - tbar
        h = np.arctan2(-u_xi, u_eta) - x[:, I_DELTA] - x[:, I_PSI] + x[:, I_EZ] * lead - command
        y = wrap_pi(mean - h)
        H = np.zeros((self.B, self.n))
        H[:, km.I_U_XI] = -u_eta / r2
        H[:, km.I_U_ETA] = u_xi / r2
        H[:, I_DELTA] = -1.0
        H[:, I_PSI] = -1.0
        H[:, I_EZ] = lead
        PH = rows(H, P)                                              # P H^T per run (B, n)
        S = r.copy()
        for j in range(self.n):                                      # H P H^T + r, in a fixed order
            S = S + H[:, j] * PH[:, j]
        # the platform's azimuth must be known well enough to linearise atan2 about it
        az_var = (H[:, km.I_U_XI] * (P[:, km.I_U_XI, km.I_U_XI] * H[:, km.I_U_XI]
                                      + P[:, km.I_U_XI, km.I_U_ETA] * H[:, km.I_U_ETA])
                  + H[:, km.I_U_ETA] * (P[:, km.I_U_ETA, km.I_U_XI] * H[:, km.I_U_XI]
                                        + P[:, km.I_U_ETA, km.I_U_ETA] * H[:, km.I_U_ETA]))
        ready = due & (az_var < READY_SIGMA ** 2)
        moved = ready & (y ** 2 > self.p.innovation_gate ** 2 * S)
        take = ready & ~moved
        if take.any():
            K = PH / S[:, None]
            w = take.astype(float)
            x = x + (w * y)[:, None] * K
            P = P - w[:, None, None] * (K[:, :, None] * PH[:, None, :])
            P = 0.5 * (P + np.swapaxes(P, 1, 2))
            self.window_sigma = np.where(take, np.sqrt(r), self.window_sigma)
            self.windows = self.windows + take
        # the difference from the previous window of this position, for the residual's variance
        # (from the first window on: it needs no estimate)
        seen = due & ~moved
        d = wrap_pi(mean - self._lam - self._prev)
        add = seen & self._has_prev
        self._k = self._k + add
        self._sd = self._sd + np.where(add, d, 0.0)
        self._sd2 = self._sd2 + np.where(add, d * d, 0.0)
        self._prev = np.where(seen, mean, self._prev)
        self._has_prev = self._has_prev | seen
        return x, P, moved
