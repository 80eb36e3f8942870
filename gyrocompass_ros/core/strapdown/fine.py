"""The fine-alignment filter's model: one object that owns the states and their
arithmetic (DESIGN.md §8).

Error states, NED, feedback form (the estimate is corrected after every update and the
state mean is zero again): ``V`` the velocity error (3, the measured states: the vehicle
is parked, so the computed velocity is the error), ``PSI`` the attitude error (3:
true = (I + [psi x]) estimate), ``BG`` the gyro bias (3, body), ``BA`` the accelerometer
bias (3, body), ``GM`` the Gauss-Markov gyro bias (3, body)::

    dV'  = -2 [w_ie x] dV + [f^n x] psi + C b_a
    psi' = -[w_ie x] psi - C (b_g + b_gm)
    b_gm' = -b_gm / tau + sqrt(2 / tau) sigma_gm w

over a filter interval ``T`` with the interval's mean specific force ``f^n`` and mean
attitude ``C`` (the integral of ``C_nb dt`` over ``T``: exact for body-fixed biases while
the IMU rotates).  ``F = expm(A T)`` in closed form to the orders that matter (``|w_ie T|``
is 7e-5: second order in it; the Gauss-Markov decay exactly).  Process noise: ARW on
``psi``, VRW on ``V`` and its coupling through ``[f x]``, the Gauss-Markov driving noise,
and while the IMU rotates its scale-factor and misalignment errors (``(sf^2 + mis^2) |alpha|
pi`` per interval of rotation ``alpha``: a half turn's worth of the errors, spread over it).

``transition`` builds every run's ``F`` and ``Q`` in one compiled loop; the predict and the
gated update are ``core.kalman_batch``'s (``predict_each``, ``update_gated``), so the
products run in ``core.linalg``'s fixed order.
"""
from __future__ import annotations

import numpy as np

from ..compiled import kernel

from ..units import DEG, EARTH_RATE
from .earth import normal_gravity
from .integrate import mm3, mt3
from .params import sensor_si
from .rotations import heading_gradient

N_STATE = 15
NAMES = ('dv_n', 'dv_e', 'dv_d', 'psi_n', 'psi_e', 'psi_d', 'bg_x', 'bg_y', 'bg_z', 'ba_x', 'ba_y', 'ba_z',
         'gm_x', 'gm_y', 'gm_z')
V, PSI, BG, BA, GM = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
N_MEAS = 3


def _transition_py(T, f, C, wie, tau, arw2, vrw2, gm_var, turn_var, F, Q):
    """Every run's ``F``, ``Q`` (B, 15, 15) over ``T`` from its mean ``f`` (B, 3), ``C`` (B, 3, 3)
    and rotation noise ``turn_var`` (B,)."""
    B = f.shape[0]
    W = np.zeros((3, 3))                     # -[w_ie x]
    W[0, 1], W[0, 2] = wie[2], -wie[1]
    W[1, 0], W[1, 2] = -wie[2], wie[0]
    W[2, 0], W[2, 1] = wie[1], -wie[0]
    W2 = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            for k in range(3):
                W2[i, j] += W[i, k] * W[k, j]
    e = np.exp(-T / tau)
    Tg = tau * (1.0 - e)                     # int_0^T e^{-s/tau} ds
    Tg2 = tau * T - tau * Tg                 # int_0^T (T - s) e^{-s/tau} ds
    Fv = np.zeros((3, 3))
    WC = np.zeros((3, 3))
    FC = np.zeros((3, 3))
    FW = np.zeros((3, 3))
    for b in range(B):
        Fb = F[b]
        Qb = Q[b]
        for i in range(15):
            for j in range(15):
                Fb[i, j] = 0.0
                Qb[i, j] = 0.0
            Fb[i, i] = 1.0
        fx, fy, fz = f[b, 0], f[b, 1], f[b, 2]
        Fv[0, 0], Fv[0, 1], Fv[0, 2] = 0.0, -fz, fy          # [f x]
        Fv[1, 0], Fv[1, 1], Fv[1, 2] = fz, 0.0, -fx
        Fv[2, 0], Fv[2, 1], Fv[2, 2] = -fy, fx, 0.0
        Cb = C[b]
        for i in range(3):
            for j in range(3):
                acc_wc = 0.0
                acc_fc = 0.0
                acc_fw = 0.0
                for k in range(3):
                    acc_wc += W[i, k] * Cb[k, j]
                    acc_fc += Fv[i, k] * Cb[k, j]
                    acc_fw += Fv[i, k] * W[k, j]
                WC[i, j] = acc_wc
                FC[i, j] = acc_fc
                FW[i, j] = acc_fw
        for i in range(3):
            for j in range(3):
                Fb[i, j] += 2.0 * W[i, j] * T                    # Coriolis, -2 [w_ie x]
                acc_vp = FW[i, j]                                 # (2 W [f x] + [f x] W) T^2 / 2
                acc_va = 0.0
                for k in range(3):
                    acc_vp += 2.0 * W[i, k] * Fv[k, j]
                    acc_va += W[i, k] * Cb[k, j]
                Fb[i, 3 + j] = Fv[i, j] * T + 0.5 * acc_vp * T * T
                Fb[i, 6 + j] = -FC[i, j] * T * T / 2.0
                Fb[i, 9 + j] = Cb[i, j] * T + acc_va * T * T
                Fb[i, 12 + j] = -FC[i, j] * Tg2
                Fb[3 + i, 3 + j] += W[i, j] * T + 0.5 * W2[i, j] * T * T
                Fb[3 + i, 6 + j] = -Cb[i, j] * T - 0.5 * WC[i, j] * T * T
                Fb[3 + i, 12 + j] = -Cb[i, j] * Tg - WC[i, j] * Tg2
        for i in range(3):
            Fb[12 + i, 12 + i] = e
        # process noise: ARW on psi (and through [f x] into V), VRW on V, GM driving noise
        pv = arw2 + turn_var[b]
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += Fv[i, k] * Fv[j, k]
                Qb[i, j] = acc * pv * T * T * T / 3.0
                Qb[i, 3 + j] = Fv[i, j] * pv * T * T / 2.0
                Qb[3 + j, i] = Qb[i, 3 + j]
            Qb[i, i] += vrw2 * T
            Qb[3 + i, 3 + i] = pv * T
            Qb[12 + i, 12 + i] = gm_var * (1.0 - e * e)


# compiled (core.compiled): these loops are the implementation
_transition = kernel()(_transition_py)


class FineModel:
    """The fine filter's model for the parameters ``p`` (a ``StrapdownAlignmentParams``).

    Attributes
    ----------
    n, names : int, tuple of str
        State size and names (blocks :data:`V`, :data:`PSI`, :data:`BG`, :data:`BA`, :data:`GM`).
    g, w_ie : float, ndarray (3,)
        Normal gravity and Earth rate in NED at the site.
    """
    n = N_STATE
    names = NAMES
    blocks = dict(V=V, PSI=PSI, BG=BG, BA=BA, GM=GM)

    def __init__(self, p):
        self.p = p
        self.lat = p.latitude_deg * DEG
        self.g = float(normal_gravity(self.lat, p.height_m))
        self.w_ie = np.array([EARTH_RATE * np.cos(self.lat), 0.0, -EARTH_RATE * np.sin(self.lat)])
        self.grade = sensor_si(p)
        self.turn_var_rate = (self.grade['scale_factor'] ** 2 + self.grade['misalignment'] ** 2) * np.pi

    def prior(self, Lg, La, noise_cov) -> np.ndarray:
        """``P0`` (B, n, n) from the coarse alignment's error maps (:meth:`CoarseAlignment.prior`):
        ``psi = Lg (b_g + b_gm) + La b_a + noise``, correlated with the bias priors."""
        s = self.grade
        B = Lg.shape[0]
        Sg, Sa, Sm = s['gyro_bias'] ** 2, s['accel_bias'] ** 2, s['gm_sigma'] ** 2
        P = np.zeros((B, self.n, self.n))
        P[:, V, V] = np.eye(3) * self.p.zero_velocity_sigma_m_s ** 2
        LLg = mm3(Lg, mt3(Lg))
        LLa = mm3(La, mt3(La))
        P[:, PSI, PSI] = (Sg + Sm) * LLg + Sa * LLa + noise_cov
        P[:, BG, BG] = np.eye(3) * Sg
        P[:, BA, BA] = np.eye(3) * Sa
        P[:, GM, GM] = np.eye(3) * Sm
        P[:, PSI, BG] = Lg * Sg
        P[:, PSI, GM] = Lg * Sm
        P[:, PSI, BA] = La * Sa
        P[:, BG, PSI] = np.swapaxes(P[:, PSI, BG], 1, 2)
        P[:, GM, PSI] = np.swapaxes(P[:, PSI, GM], 1, 2)
        P[:, BA, PSI] = np.swapaxes(P[:, PSI, BA], 1, 2)
        return P

    def diffuse_prior(self, batch: int, attitude_rad: float) -> np.ndarray:
        """``P0`` (B, n, n) at the first sample: velocity zero (parked), attitude unknown within
        ``attitude_rad``, the biases within the grade's priors."""
        s = self.grade
        P = np.zeros((batch, self.n, self.n))
        P[:, V, V] = np.eye(3) * self.p.zero_velocity_sigma_m_s ** 2
        P[:, PSI, PSI] = np.eye(3) * attitude_rad ** 2
        P[:, BG, BG] = np.eye(3) * s['gyro_bias'] ** 2
        P[:, BA, BA] = np.eye(3) * s['accel_bias'] ** 2
        P[:, GM, GM] = np.eye(3) * s['gm_sigma'] ** 2
        return P

    def transition(self, T: float, f_n: np.ndarray, C_mean: np.ndarray, rotation: np.ndarray):
        """``(F, Q)`` (B, n, n) over ``T`` [s] with each run's mean specific force ``f_n`` (B, 3),
        mean attitude ``C_mean`` (B, 3, 3) and the interval's rotation angle ``rotation`` (B,) [rad]
        (zero at rest)."""
        s = self.grade
        B = f_n.shape[0]
        F, Q = np.empty((B, self.n, self.n)), np.empty((B, self.n, self.n))
        turn = self.turn_var_rate * np.abs(np.asarray(rotation, float)) / max(T, 1e-9)
        _transition(float(T), np.ascontiguousarray(f_n), np.ascontiguousarray(C_mean), self.w_ie,
                    float(s['gm_tau']), s['arw'] ** 2, s['vrw'] ** 2, s['gm_sigma'] ** 2,
                    np.ascontiguousarray(turn), F, Q)
        return F, Q

    def measurement_noise(self) -> np.ndarray:
        """Variances of the zero-velocity measurement (N, E, D), ``(3,)``."""
        return np.full(N_MEAS, self.p.zero_velocity_sigma_m_s ** 2)

    @staticmethod
    def measurement(v_nominal: np.ndarray) -> np.ndarray:
        """The zero-velocity measurement of the first states (``H = [I 0]``): the computed velocity."""
        return np.asarray(v_nominal, float)

    def heading_gradient(self, C_nv: np.ndarray) -> np.ndarray:
        """``d heading / d x`` (B, n): the heading error is ``-J x``; only ``PSI`` enters."""
        J = np.zeros((C_nv.shape[0], self.n))
        J[:, PSI] = heading_gradient(C_nv)
        return J
