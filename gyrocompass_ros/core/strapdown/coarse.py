"""Coarse (analytic) alignment in the inertial frame, robust to sway (DESIGN.md §8).

Averaging the gyro rates fails on a swaying vehicle (hundreds of deg/h of sway against
15 deg/h of Earth rate), so the attitude is found in inertial space instead.  The
integrator keeps the body attitude relative to its start, ``C_b0b(t)`` (the sway is in
it, measured), so the specific force seen in that fixed frame is
``m(t) = C_b0b f^b = C_b0i0 u(t) + C_b0b b_a``, where ``u(t) = C_i0n(t) [0, 0, -g]`` is gravity's
direction turning with the Earth (``i0``: the NED frame at the start, frozen in inertial
space).  A line fitted to each over the window, ``m ~ M0 + M1 (t - tbar)`` and
``u ~ U0 + U1 (t - tbar)``, gives two vector pairs: the means (the vertical: levelling)
and the slopes (``U1 = Omega cos(lat) g`` east: the heading).  The accelerometer bias
drops out of the slope, so the heading does not depend on it; TRIAD on the two pairs
gives ``C_i0b0`` and so the attitude at any time, ``C_nb(t) = C_ni0(t) C_i0b0 C_b0b(t)``.

Its errors, the prior of the fine filter (:meth:`CoarseAlignment.prior`):

* tilt from the horizontal accelerometer bias, ``psi_N = b_E / g``, ``psi_E = -b_N / g``;
* heading from the east gyro bias, ``psi_D = e_E / (Omega cos lat)``, and the gyro bias
  turning the attitude from the window's centre to its end, ``-C_nb e (t_c - tbar)``;
* noise: the slope of a random walk (ARW ``N``) over ``T``, ``6 N^2 / (5 T)`` over
  ``(Omega cos lat)^2``; the slope of white specific force (VRW), ``12 VRW^2 / T^3`` over
  ``(g Omega cos lat)^2``; the mean tilt, ``VRW^2 / (g^2 T)`` and the attitude walk ``N^2 T / 2``.
"""
from __future__ import annotations

import numpy as np

from ..units import DEG, EARTH_RATE
from .earth import normal_gravity
from .integrate import mm3, mt3
from .params import sensor_si
from .rotations import axis_angle


class CoarseAlignment:
    """The running fit of one coarse window, ``B`` runs; feed it rest intervals with :meth:`add`."""

    def __init__(self, p, batch: int):
        self.lat = p.latitude_deg * DEG
        self.g = float(normal_gravity(self.lat, p.height_m))
        self.rate = EARTH_RATE
        self.axis = np.array([np.cos(self.lat), 0.0, -np.sin(self.lat)])
        self.f0 = np.array([0.0, 0.0, -self.g])
        self.grade = sensor_si(p)
        self.B = batch
        self.S = np.zeros(3)                 # sum T, T t, T t^2
        self.SM = np.zeros((batch, 3))       # sum dV, t dV (b0 frame)
        self.SMt = np.zeros((batch, 3))
        self.SU = np.zeros(3)
        self.SUt = np.zeros(3)
        self.t_start = None
        self.t_end = None

    def frame(self, t: float) -> np.ndarray:
        """``C_i0n(t)``: the NED frame at elapsed ``t`` in the start's, (3, 3)."""
        return axis_angle(self.axis, self.rate * t)

    def du(self, t0: float, t1: float) -> np.ndarray:
        """``int_t0^t1 C_i0n(s) [0, 0, -g] ds`` (exact)."""
        k, v, w = self.axis, self.f0, self.rate
        par = k * (k @ v)
        perp = v - par
        return (par * (t1 - t0) + perp * (np.sin(w * t1) - np.sin(w * t0)) / w
                + np.cross(k, v) * (np.cos(w * t0) - np.cos(w * t1)) / w)

    def add(self, t0: float, t1: float, dV: np.ndarray) -> None:
        """The rest interval ``[t0, t1]`` (elapsed) with its velocity increments ``dV`` (B, 3) in b0."""
        if self.t_start is None:
            self.t_start = t0
        self.t_end = t1
        T, tm = t1 - t0, 0.5 * (t0 + t1)
        self.S += (T, T * tm, T * tm * tm)
        self.SM += dV
        self.SMt += tm * dV
        du = self.du(t0, t1)
        self.SU += du
        self.SUt += tm * du

    @property
    def span(self) -> float:
        return 0.0 if self.t_start is None else self.t_end - self.t_start

    def _lines(self):
        s0, s1, s2 = self.S
        den = s0 * s2 - s1 * s1
        M0, U0 = self.SM / s0, self.SU / s0
        M1 = (s0 * self.SMt - s1 * self.SM) / den
        U1 = (s0 * self.SUt - s1 * self.SU) / den
        return M0, M1, U0, U1, s1 / s0

    def solve(self):
        """``(C_i0b0 (B, 3, 3), tbar)``: TRIAD on the means (primary) and the slopes."""
        M0, M1, U0, U1, tbar = self._lines()
        Cb = _triad(M0, M1)                           # (B, 3, 3) columns: the body triad
        Cu = _triad(U0[None], U1[None])               # (1, 3, 3)
        return mm3(Cu, mt3(Cb)), tbar                 # C_i0b0 = [r][e]^T

    def prior(self, C_nb: np.ndarray, t_c: float, tbar: float):
        """The coarse errors at elapsed ``t_c`` as linear maps of the biases, and the noise.

        Returns ``(Lg (B, 3, 3), La (B, 3, 3), noise_cov (3, 3))`` with
        ``psi = Lg (b_g + b_gm) + La b_a + noise`` (``psi`` in NED: true = (I + [psi x]) estimate).
        The errors are those of the fit at ``tbar``, carried to ``t_c`` by the Earth rate
        (``psi' = -w_ie x psi``: a heading error tilts the estimate at ``Omega cos lat psi_D``).
        """
        g, T = self.g, max(self.span, 1e-9)
        un = self.rate * np.cos(self.lat)
        Lg = -C_nb * (t_c - tbar)
        Lg[:, 2, :] += C_nb[:, 1, :] / un
        La = np.zeros_like(C_nb)
        La[:, 0, :] = C_nb[:, 1, :] / g
        La[:, 1, :] = -C_nb[:, 0, :] / g
        N, vrw = self.grade['arw'], self.grade['vrw']
        tilt = vrw ** 2 / (g ** 2 * T) + N ** 2 * T / 2
        head = 6 * N ** 2 / (5 * T * un ** 2) + 12 * vrw ** 2 / (T ** 3 * (g * un) ** 2) + N ** 2 * T / 2
        w = self.rate * self.axis
        M = np.eye(3) - (t_c - tbar) * np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        Lg = mm3(M[None], Lg + C_nb * (t_c - tbar)) - C_nb * (t_c - tbar)
        La = mm3(M[None], La)
        return Lg, La, M @ np.diag([tilt, tilt, head]) @ M.T


def _norm(v) -> np.ndarray:
    return np.sqrt(v[..., 0:1] ** 2 + v[..., 1:2] ** 2 + v[..., 2:3] ** 2)


def _triad(a, b) -> np.ndarray:
    """Orthonormal triads (..., 3, 3), columns ``a/|a|``, ``a x b / |a x b|``, their cross."""
    e1 = a / _norm(a)
    c = np.cross(a, b)
    e2 = c / _norm(c)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)
