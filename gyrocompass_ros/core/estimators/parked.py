"""Windows of gimbal readings on a parked vehicle, batched over runs.

The gimbal reading is the platform's azimuth less the vehicle's heading (and the angle
sensor's error).  On a parked vehicle -- its heading constant, its swing zero-mean --
the mean of a window of readings, brought forward to the window's end by the platform's
known motion (``Lambda``: the hold loop's, from the readings), differs from the previous
window's by the unknown azimuth drift over the window and the difference of the two
windows' swing residuals.  :class:`GimbalWindows` keeps those windows:

* each window is ``window_s`` long and weighted by a triangular taper, which leaves of a
  swing much faster than the window a residual of ~ ``(period / window)^2`` of its
  amplitude in the mean (a flat mean: ~ ``period / window``);
* the residual's variance is measured, not told: the variance of the window means of a
  position about their straight line (the line is the unknown azimuth drift's walk),
  pooled over the positions, used at its 95 % upper confidence bound for its degrees of
  freedom.  A swing much faster than the window leaves white residuals; a slower one, up
  to the span of the positions, shows its whole excursion there, so the windows of a
  slowly swinging vehicle carry little.  Until the windows have two degrees of freedom a
  window measures nothing (:attr:`Window.measured` false) but the first, whose mean
  counts as one reading (the variance of the readings in it);
* :meth:`GimbalWindows.jumped` says where a window's difference from the previous one is
  beyond ``gate`` of what the differences so far allow: the vehicle turned.

The parked Kalman model measures the vehicle's heading with the windows
(``kalman_parked``); double gyrocompassing uses :meth:`jumped` to invalidate a position
inside which the vehicle turned.  A turn of the platform (indexing) ends the windows of
its position; the residual statistics carry over (the same swing).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.special import gammaincinv

from ..angles import wrap_pi
from .base import MODEL_HEADING_SIGMA

_CONFIDENCE = 0.95       # the residual's variance is used at this upper confidence bound


def variance_bound(dof) -> np.ndarray:
    """Factor of a sample variance with ``dof`` degrees of freedom to its upper bound at
    :data:`_CONFIDENCE`: ``dof / chi2.ppf(1 - confidence, dof)``."""
    dof = np.maximum(dof, 1)
    return dof / (2.0 * gammaincinv(dof / 2.0, 1.0 - _CONFIDENCE))


class Window(NamedTuple):
    """A closed window of the runs ``due`` (each (B,); meaningful where ``due``)."""
    due: np.ndarray          # bool: the runs whose window closed at this sample
    mean: np.ndarray         # the tapered mean of the readings brought forward to its end,
                             # relative to the nominal angle [rad]
    tbar: np.ndarray         # the tapered mean time of its readings [s]
    noise: np.ndarray        # the variance of ``mean``'s residual [rad^2] (its upper bound)
    diff: np.ndarray         # mean less the previous window's brought forward [rad] (nan: none)
    measured: np.ndarray     # bool: ``noise`` is measured (or the run's first window: one reading)


class GimbalWindows:
    """Consecutive tapered windows of gimbal readings at rest, per run (module docstring)."""

    def __init__(self, window_s: float, noise_var: float, batch: int):
        self.window_s = float(window_s)
        self.noise_var = float(noise_var)        # the reading's white noise [rad^2]
        self.B = batch
        self.reset()

    def reset(self, runs=None) -> None:
        """Forget everything (or the runs of mask ``runs``)."""
        B = self.B
        if runs is None or not hasattr(self, '_n'):
            runs = np.ones(B, bool)
            self._t0 = np.full(B, np.nan)
            self._n, self._n2, self._st = np.zeros(B), np.zeros(B), np.zeros(B)
            self._sc, self._sc2, self._lam = np.zeros(B), np.zeros(B), np.zeros(B)
            self._has_prev, self._prev = np.zeros(B, bool), np.zeros(B)
            self._k, self._sd, self._sd2 = np.zeros(B), np.zeros(B), np.zeros(B)
            # the position's windows about their line: anchored means a (relative to the first),
            # times s (relative to the first), their sums; the pooled squares and dof of the
            # positions before; windows closed in all
            self._anchor, self._a0, self._s0 = np.zeros(B), np.zeros(B), np.zeros(B)
            self._line = np.zeros((6, B))          # n, S_s, S_ss, S_a, S_sa, S_aa
            self._pool_ss, self._pool_dof, self._count = np.zeros(B), np.zeros(B), np.zeros(B)
        self._open(runs, np.nan)
        for a in (self._has_prev, self._k, self._sd, self._sd2, self._anchor, self._pool_ss, self._pool_dof,
                  self._count):
            a[runs] = 0
        self._line[:, runs] = 0.0

    def _open(self, runs, t) -> None:
        """Begin a new window for ``runs`` at time ``t`` (nan: at their next sample at rest)."""
        self._t0 = np.where(runs, t, self._t0)
        for a in (self._n, self._n2, self._st, self._sc, self._sc2, self._lam):
            a[runs] = 0.0

    def add_motion(self, angle) -> None:
        """The platform's known azimuth motion over the interval that ended at the next sample [rad]."""
        self._lam += angle
        self._anchor += angle

    def _line_ss(self) -> tuple[np.ndarray, np.ndarray]:
        """The squares of the position's windows about their straight line, and its dof."""
        n, ss_, s_ss, s_a, s_sa, s_aa = self._line
        nn = np.maximum(n, 1.0)
        var_s = s_ss - ss_ ** 2 / nn
        cov = s_sa - ss_ * s_a / nn
        ss = s_aa - s_a ** 2 / nn - np.where(var_s > 0, cov ** 2 / np.where(var_s > 0, var_s, 1.0), 0.0)
        return np.maximum(ss, 0.0), np.maximum(n - 2.0, 0.0)

    def _end_position(self) -> None:
        """A turn: the position's windows join the pool, the next position's line starts afresh."""
        ss, dof = self._line_ss()
        self._pool_ss += ss
        self._pool_dof += dof
        self._line[:] = 0.0
        self._anchor[:] = 0.0

    def take(self, t: float, gimbal, command: float, turning: bool) -> Window | None:
        """Take the sample at ``t``; the windows that closed with it (None: none did).

        ``command`` is the nominal gimbal angle (the position at rest); in a turn the windows
        of the position end, and the next begins at the first sample at rest after it.
        """
        if turning:
            if self._has_prev.any() or self._line[0].any():
                self._end_position()
            self._open(np.ones(self.B, bool), np.nan)
            self._has_prev[:] = False
            return None
        start = np.isnan(self._t0)
        if start.any():                          # the sample is the reference of a new window
            self._open(start, t)
            if start.all():
                return None
        c = wrap_pi(np.asarray(gimbal, float) - command) - self._lam
        w = np.where(start, 0.0, np.clip(1.0 - np.abs(2.0 * (t - self._t0) / self.window_s - 1.0), 0.0, 1.0))
        self._n += w
        self._n2 += w * w
        self._st += w * t
        self._sc += w * c
        self._sc2 += w * c * c
        due = ~start & (t - self._t0 >= self.window_s - 1e-9) & (self._n2 > 0.0)
        if not due.any():
            return None
        n = np.maximum(self._n, 1e-300)                            # the weights' sum
        mean = self._sc / n + self._lam                             # brought forward to t
        within = np.maximum(self._sc2 / n - (self._sc / n) ** 2, 0.0)
        # the residual's variance: the windows before this one about their lines, pooled
        ss, dof = self._line_ss()
        ss, dof = ss + self._pool_ss, dof + self._pool_dof
        measured = dof >= 2.0
        noise = np.where(measured, ss / np.maximum(dof, 1.0) * variance_bound(dof), within + self.noise_var)
        n_eff = n ** 2 / np.maximum(self._n2, 1e-300)               # independent readings the taper averages
        noise = np.maximum(noise, self.noise_var / np.maximum(n_eff, 1.0) + MODEL_HEADING_SIGMA ** 2)
        diff = np.where(self._has_prev, wrap_pi(mean - self._lam - self._prev), np.nan)
        return Window(due, mean, self._st / n, noise, diff, measured | (self._count == 0))

    def jumped(self, win: Window, gate: float) -> np.ndarray:
        """The runs whose window's difference from the previous one is beyond ``gate`` sigmas of
        what the differences so far allow (bool (B,); needs three of them: two dof)."""
        k = self._k
        mean_d = self._sd / np.maximum(k, 1.0)
        spread = self._sd2 - self._sd ** 2 / np.maximum(k, 1.0)
        var_d = spread / np.maximum(k - 1.0, 1.0) * variance_bound(k - 1.0) * (1.0 + 1.0 / np.maximum(k, 1.0))
        var_d = np.maximum(var_d, 2.0 * (self.noise_var + MODEL_HEADING_SIGMA ** 2))
        with np.errstate(invalid='ignore'):
            return win.due & (k >= 3) & np.isfinite(win.diff) & ((win.diff - mean_d) ** 2 > gate ** 2 * var_d)

    def close(self, win: Window, t: float, seen) -> None:
        """Close the windows of ``win`` at ``t``: the runs ``seen`` count theirs in the residual
        statistics (a window that showed a turn of the vehicle does not), and a new one begins."""
        add = seen & self._has_prev
        d = np.where(add, win.diff, 0.0)
        self._k = self._k + add
        self._sd = self._sd + d
        self._sd2 = self._sd2 + d * d
        self._prev = np.where(seen, win.mean, self._prev)
        # the window's mean anchored at the position's start (less the known motion since), on its line
        a = win.mean - self._anchor
        first = seen & (self._line[0] == 0)
        self._a0 = np.where(first, a, self._a0)
        self._s0 = np.where(first, t, self._s0)
        a = np.where(seen, wrap_pi(a - self._a0), 0.0)
        s_ = np.where(seen, t - self._s0, 0.0)
        w = seen.astype(float)
        self._line += np.stack([w, s_, s_ * s_, a, s_ * a, a * a])
        self._count = self._count + seen
        self._has_prev = self._has_prev | seen
        self._open(win.due, t)
