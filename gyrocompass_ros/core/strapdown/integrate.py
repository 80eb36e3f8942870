"""The high-rate strapdown integration, compiled: IMU increments into attitude and velocity
increments of each filter interval, with coning and sculling corrections.

Per run the integrator keeps the body attitude relative to its own start in inertial
space, ``q_b0b`` (gyros only: no Earth rate, no navigation frame), and for the current
filter interval the velocity increment in the b0 frame ``dV``, the integral of
``C_b0b dt`` (the interval's mean attitude, which maps body-fixed biases) and its length.
Each sample ``k`` (increments ``a_k = dtheta_k - b_g dt``, ``w_k = dv_k - b_a dt``; rates
become increments by the trapezoid) is taken with the two-sample corrections (Savage)::

    phi_k = a_k + a_{k-1} x a_k / 12                                   (coning)
    dv_k' = w_k + a_k x w_k / 2 + (a_{k-1} x w_k + w_{k-1} x a_k) / 12  (rotation, sculling)
    dV += C_b0b(k-1) dv_k',   q_b0b <- q_b0b (x) exp(phi_k)

so a swaying IMU's coning motion costs no attitude error to the order that matters
(``(w h)^4``).  Everything is summed per run in a fixed order (no BLAS), so a run's
numbers do not depend on its batch.
"""
from __future__ import annotations

import numpy as np

from ..compiled import kernel


def _quat_to_dcm_py(q, C):
    w, x, y, z = q[0], q[1], q[2], q[3]
    C[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    C[0, 1] = 2.0 * (x * y - w * z)
    C[0, 2] = 2.0 * (x * z + w * y)
    C[1, 0] = 2.0 * (x * y + w * z)
    C[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    C[1, 2] = 2.0 * (y * z - w * x)
    C[2, 0] = 2.0 * (x * z - w * y)
    C[2, 1] = 2.0 * (y * z + w * x)
    C[2, 2] = 1.0 - 2.0 * (x * x + y * y)


def _integrate_py(gyro, accel, dt, rates, r_prev, bg, ba, q, a_prev, w_prev, dV, Cint):
    """Take samples ``gyro``, ``accel`` (B, n, 3) over intervals ``dt`` (n,) into the state, in place.

    With ``rates`` the samples are rates, made increments by the trapezoid with the sample
    before (``r_prev`` (B, 6), updated); else increments.  ``bg``, ``ba`` (B, 3) the bias
    estimates subtracted; ``q`` (B, 4) attitude; ``a_prev``, ``w_prev`` (B, 3) the previous
    corrected increments (zero after a start); ``dV`` (B, 3) and ``Cint`` (B, 3, 3) the
    interval's accumulators.
    """
    B, n = gyro.shape[0], gyro.shape[1]
    C0 = np.empty((3, 3))
    C1 = np.empty((3, 3))
    a = np.empty(3)
    w = np.empty(3)
    phi = np.empty(3)
    s = np.empty(3)
    qn = np.empty(4)
    for b in range(B):
        _quat_to_dcm(q[b], C0)
        for k in range(n):
            h = dt[k]
            for i in range(3):
                if rates:
                    th = 0.5 * (r_prev[b, i] + gyro[b, k, i]) * h
                    vv = 0.5 * (r_prev[b, 3 + i] + accel[b, k, i]) * h
                    r_prev[b, i] = gyro[b, k, i]
                    r_prev[b, 3 + i] = accel[b, k, i]
                else:
                    th = gyro[b, k, i]
                    vv = accel[b, k, i]
                a[i] = th - bg[b, i] * h
                w[i] = vv - ba[b, i] * h
            ap, wp = a_prev[b], w_prev[b]
            phi[0] = a[0] + (ap[1] * a[2] - ap[2] * a[1]) / 12.0
            phi[1] = a[1] + (ap[2] * a[0] - ap[0] * a[2]) / 12.0
            phi[2] = a[2] + (ap[0] * a[1] - ap[1] * a[0]) / 12.0
            s[0] = w[0] + 0.5 * (a[1] * w[2] - a[2] * w[1]) + (ap[1] * w[2] - ap[2] * w[1]
                                                              + wp[1] * a[2] - wp[2] * a[1]) / 12.0
            s[1] = w[1] + 0.5 * (a[2] * w[0] - a[0] * w[2]) + (ap[2] * w[0] - ap[0] * w[2]
                                                              + wp[2] * a[0] - wp[0] * a[2]) / 12.0
            s[2] = w[2] + 0.5 * (a[0] * w[1] - a[1] * w[0]) + (ap[0] * w[1] - ap[1] * w[0]
                                                              + wp[0] * a[1] - wp[1] * a[0]) / 12.0
            for i in range(3):
                dV[b, i] += C0[i, 0] * s[0] + C0[i, 1] * s[1] + C0[i, 2] * s[2]
                a_prev[b, i] = a[i]
                w_prev[b, i] = w[i]
            a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
            if a2 > 1e-4:
                ang = np.sqrt(a2)
                cw = np.cos(0.5 * ang)
                sw = np.sin(0.5 * ang) / ang
            else:                                 # the series, exact to rounding below 0.01 rad
                cw = 1.0 - a2 / 8.0 + a2 * a2 / 384.0 - a2 * a2 * a2 / 46080.0
                sw = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0 - a2 * a2 * a2 / 645120.0
            rx, ry, rz = sw * phi[0], sw * phi[1], sw * phi[2]
            q0, q1, q2, q3 = q[b, 0], q[b, 1], q[b, 2], q[b, 3]
            qn[0] = q0 * cw - q1 * rx - q2 * ry - q3 * rz
            qn[1] = q0 * rx + q1 * cw + q2 * rz - q3 * ry
            qn[2] = q0 * ry - q1 * rz + q2 * cw + q3 * rx
            qn[3] = q0 * rz + q1 * ry - q2 * rx + q3 * cw
            nrm = np.sqrt(qn[0] * qn[0] + qn[1] * qn[1] + qn[2] * qn[2] + qn[3] * qn[3])
            for i in range(4):
                q[b, i] = qn[i] / nrm
            _quat_to_dcm(q[b], C1)
            for i in range(3):
                for j in range(3):
                    Cint[b, i, j] += 0.5 * h * (C0[i, j] + C1[i, j])
                    C0[i, j] = C1[i, j]


def _attitudes_py(q, C):
    for b in range(q.shape[0]):
        _quat_to_dcm(q[b], C[b])


def _mm3_py(A, B, out):
    """``out[b] = A[b] B[b]`` for stacks of 3x3 (a stack of one broadcasts), summed in order."""
    n = out.shape[0]
    for b in range(n):
        Ab = A[0] if A.shape[0] == 1 else A[b]
        Bb = B[0] if B.shape[0] == 1 else B[b]
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += Ab[i, k] * Bb[k, j]
                out[b, i, j] = acc


def _mv3_py(A, x, out):
    """``out[b] = A[b] x[b]`` (3x3 by 3; a stack of one broadcasts)."""
    n = out.shape[0]
    for b in range(n):
        Ab = A[0] if A.shape[0] == 1 else A[b]
        xb = x[0] if x.shape[0] == 1 else x[b]
        for i in range(3):
            out[b, i] = Ab[i, 0] * xb[0] + Ab[i, 1] * xb[1] + Ab[i, 2] * xb[2]


# compiled (core.compiled): these loops are the implementation
_quat_to_dcm = kernel()(_quat_to_dcm_py)
_integrate = kernel()(_integrate_py)
_attitudes = kernel()(_attitudes_py)
_mm3 = kernel()(_mm3_py)
_mv3 = kernel()(_mv3_py)


def mm3(A, B) -> np.ndarray:
    """Stacked 3x3 products ``A B`` ((B or 1, 3, 3) each) in a fixed order."""
    A = np.ascontiguousarray(A, dtype=float).reshape(-1, 3, 3)
    B = np.ascontiguousarray(B, dtype=float).reshape(-1, 3, 3)
    out = np.empty((max(A.shape[0], B.shape[0]), 3, 3))
    _mm3(A, B, out)
    return out


def mv3(A, x) -> np.ndarray:
    """Stacked ``A x`` ((B or 1, 3, 3) by (B or 1, 3))."""
    A = np.ascontiguousarray(A, dtype=float).reshape(-1, 3, 3)
    x = np.ascontiguousarray(x, dtype=float).reshape(-1, 3)
    out = np.empty((max(A.shape[0], x.shape[0]), 3))
    _mv3(A, x, out)
    return out


def mt3(A) -> np.ndarray:
    """Stacked transposes."""
    return np.ascontiguousarray(np.swapaxes(A, -1, -2))


class Integrator:
    """The high-rate integration of ``B`` runs (see the module docstring).

    :meth:`take` feeds samples (rates or increments with their stamps); :meth:`interval`
    returns and clears the current interval's ``(T, dV, Cint)``.  ``attitude()`` is ``C_b0b`` now.
    """

    def __init__(self, batch: int):
        self.B = batch
        self.q = np.zeros((batch, 4))
        self.q[:, 0] = 1.0
        self.a_prev = np.zeros((batch, 3))
        self.w_prev = np.zeros((batch, 3))
        self.bg = np.zeros((batch, 3))
        self.ba = np.zeros((batch, 3))
        self.t_prev: float | None = None
        self._rate_prev = None
        self.clear()

    def clear(self) -> None:
        self.T = 0.0
        self.dV = np.zeros((self.B, 3))
        self.Cint = np.zeros((self.B, 3, 3))

    def take(self, t, gyro, accel, increments: bool) -> None:
        """Samples at stamps ``t`` (n,): ``gyro``, ``accel`` (B, n, 3) rates or increments.

        The first sample ever only starts the clock (an increment ending at it, or a rate at
        it, says nothing of the time after).
        """
        t = np.asarray(t, float)
        if t.size == 0:
            return
        if self.t_prev is None:
            self.t_prev = float(t[0])
            self._rate_prev = np.concatenate([gyro[:, 0], accel[:, 0]], axis=1)
            t, gyro, accel = t[1:], gyro[:, 1:], accel[:, 1:]
            if t.size == 0:
                return
        dt = np.diff(np.concatenate([[self.t_prev], t]))
        _integrate(np.ascontiguousarray(gyro, dtype=float), np.ascontiguousarray(accel, dtype=float),
                   np.ascontiguousarray(dt), not increments, self._rate_prev, self.bg, self.ba, self.q,
                   self.a_prev, self.w_prev, self.dV, self.Cint)
        self.T += float(dt.sum())
        self.t_prev = float(t[-1])

    def attitude(self) -> np.ndarray:
        """``C_b0b`` now, (B, 3, 3)."""
        C = np.empty((self.B, 3, 3))
        _attitudes(self.q, C)
        return C
