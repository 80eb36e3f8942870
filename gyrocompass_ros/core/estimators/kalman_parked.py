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
  and amplitude, neither of which the alignment is told.  It is measured
  (``core.estimators.parked``): a position's window means, less the known motion, lie
  on the straight line of the azimuth drift's walk but for their residuals, so their
  scatter about that line, pooled over the positions, is the residual's variance, used
  at its 95 % upper confidence bound; until it has two degrees of freedom no window
  measures but the first: no averaging credit is taken on trust.  A swing slower than the window shows up
  in that scatter, and the measurement then carries little;
* across a turn the vehicle's heading is the same, up to what the model of the turn is
  good for (:data:`TURN_FIDELITY`, added to its variance at each turn);
* a window whose innovation exceeds ``innovation_gate`` of its sigmas says the vehicle is
  not parked (it turned, or drives off): the run restarts.  Headings published meanwhile
  are the platform's azimuth less the current reading, which follows the vehicle.
"""
from __future__ import annotations

import numpy as np

from .. import kalman_model as km
from ..angles import wrap_pi
from ..kalman_model import I_DELTA, I_EZ, I_PSI, N_PARKED
from ..linalg import rows
from ..params import AlignmentParams
from ..units import ARCMIN, DEG
from .base import TurnStep
from .kalman_turning import TurningModel
from .parked import GimbalWindows

READY_SIGMA = 0.5 * DEG  # a window measures once the platform azimuth is known to this (atan2 linear)
# what the model of a 180 deg turn is good for in the platform's azimuth (its linearised
# rotation of a tilted, levelling platform): the windows of the position left and of the new
# one are tied by the vehicle's heading to within this
TURN_FIDELITY = 0.01 * DEG


class ParkedModel(TurningModel):
    """The turning model on a parked vehicle: 16 states, the window measurement (module docstring)."""

    name = 'kalman_two_position'
    n = N_PARKED

    def __init__(self, p: AlignmentParams, batch: int = 1):
        self.windows = GimbalWindows(p.parked_window_s, (p.gimbal_noise_arcmin * ARCMIN) ** 2, batch)
        super().__init__(p, batch)

    def reset(self) -> None:
        super().reset()
        self.motion_step = np.zeros(self.B)
        self.windows.reset()
        self.window_sigma = np.full(self.B, np.nan)   # the last window measurement's noise [rad]
        self.measured = np.zeros(self.B, int)          # window measurements taken

    def restart_runs(self, runs) -> None:
        """Runs ``runs`` start again: their windows and residual statistics too."""
        self.windows.reset(runs)
        self.measured[runs] = 0

    def predict(self, x, P, dt: float, step: TurnStep, motion):
        x, P = super().predict(x, P, dt, step, motion)
        self.windows.add_motion(self.motion_step)
        if step.started:
            P[:, I_PSI, I_PSI] += TURN_FIDELITY ** 2
        return x, P

    def after_update(self, x, P, t: float, gimbal, command: float, turning: bool):
        """Take this sample into the windows; at a window's end, its measurement.

        Returns ``x, P`` and the runs whose window contradicts a parked vehicle (bool (B,)).
        """
        win = self.windows.take(t, gimbal, command, turning)
        if win is None:
            return x, P, np.zeros(self.B, bool)
        x, P, moved = self._measure(x, P, t, command, win)
        self.windows.close(win, t, win.due & ~moved)
        return x, P, moved

    def _measure(self, x, P, t: float, command: float, win):
        """The window measurement of the runs whose window closed, at its end ``t``."""
        r = win.noise
        u_xi, u_eta = x[:, km.I_U_XI], x[:, km.I_U_ETA]
        r2 = np.maximum(u_xi ** 2 + u_eta ** 2, 1e-30)
        lead = t - win.tbar
        h = np.arctan2(-u_xi, u_eta) - x[:, I_DELTA] - x[:, I_PSI] + x[:, I_EZ] * lead - command
        y = wrap_pi(win.mean - h)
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
        ready = win.due & win.measured & (az_var < READY_SIGMA ** 2)
        moved = ready & (y ** 2 > self.p.innovation_gate ** 2 * S)
        take = ready & ~moved
        if take.any():
            K = PH / S[:, None]
            w = take.astype(float)
            x = x + (w * y)[:, None] * K
            P = P - w[:, None, None] * (K[:, :, None] * PH[:, None, :])
            P = 0.5 * (P + np.swapaxes(P, 1, 2))
            self.window_sigma = np.where(take, np.sqrt(r), self.window_sigma)
            self.measured = self.measured + take
        return x, P, moved
