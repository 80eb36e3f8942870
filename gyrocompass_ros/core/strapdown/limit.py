"""The strapdown accuracy limit: the heading sigma of the optimal linear filter of the fine
model (:class:`~.fine.FineModel`: the same transition, noise and measurement as the
estimator, no second model), fed every interval's zero-velocity measurement from the
first sample on, for a schedule of rotations about the vertical.

The IMU is level at its true attitude (a covariance analysis: linear about the truth),
with a diffuse start (tilt and heading unknown: 1 rad), the grade's bias priors and the
estimator's zero-velocity sigma.  No filter on this model can do better; the closed forms
of DESIGN.md §8 are its limits (``test/core/test_strapdown_limit.py``):

* one position, long: ``sigma -> sigma(e_E) / (Omega cos lat)`` (the east gyro bias);
* rotations, the bias separated: ``sigma >= N / (Omega cos lat sqrt(T))`` (white gyro noise).
"""
from __future__ import annotations

import numpy as np

from .. import kalman_batch as kb
from ..units import DEG
from .fine import BA, BG, GM, PSI, V, FineModel
from .params import StrapdownAlignmentParams, StrapdownParams
from .rotations import euler_to_dcm, heading_gradient

SUB = 20                     # sub-steps of an interval for its mean attitude


def rotation_angle(t, times, angle_rad: float, duration_s: float, alternate: bool = True) -> np.ndarray:
    """Heading change at ``t`` of rotations starting at ``times`` (the model's profile)."""
    t = np.asarray(t, float)
    out = np.zeros_like(t)
    for j, t1 in enumerate(times):
        sign = -1.0 if (alternate and j % 2 == 1) else 1.0
        s = np.clip((t - t1) / duration_s, 0.0, 1.0)
        out += sign * angle_rad * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    return out


def heading_sigma(ap: StrapdownAlignmentParams, rotations=(60.0,), duration_s: float = 900.0,
                  angle_deg: float = 180.0, rate_deg_s: float = 20.0, alternate: bool = True,
                  heading_deg: float = 0.0, prior_rad: float = 1.0):
    """``(t, sigma)`` [s, rad]: the optimal filter's heading sigma after each interval's update."""
    t, s = heading_sigma_batch(ap, [rotations], duration_s, angle_deg, rate_deg_s, alternate, heading_deg,
                               prior_rad)
    return t, s[:, 0]


def heading_sigma_batch(ap: StrapdownAlignmentParams, schedules, duration_s: float = 900.0,
                        angle_deg: float = 180.0, rate_deg_s: float = 20.0, alternate: bool = True,
                        heading_deg: float = 0.0, prior_rad: float = 1.0):
    """:func:`heading_sigma` of several rotation schedules at once (one covariance per schedule,
    batched like the Monte Carlo's runs): ``(t (n,), sigma (n, S))``."""
    model = FineModel(ap)
    S = len(schedules)
    T = ap.filter_step_s
    n = int(round(duration_s / T))
    dur = 2.0 * abs(angle_deg) / rate_deg_s
    ang = angle_deg * DEG
    s = model.grade
    P0 = np.zeros((model.n, model.n))
    P0[V, V] = np.eye(3) * ap.zero_velocity_sigma_m_s ** 2
    P0[PSI, PSI] = np.eye(3) * prior_rad ** 2
    P0[BG, BG] = np.eye(3) * s['gyro_bias'] ** 2
    P0[BA, BA] = np.eye(3) * s['accel_bias'] ** 2
    P0[GM, GM] = np.eye(3) * s['gm_sigma'] ** 2
    P = np.broadcast_to(P0, (S, model.n, model.n)).copy()
    R = model.measurement_noise()
    f_n = np.broadcast_to(np.array([0.0, 0.0, -model.g]), (S, 3))
    zero = np.zeros((S, model.n))
    t_out, sig = np.empty(n), np.empty((n, S))
    sub = (np.arange(SUB) + 0.5) / SUB
    for k in range(n):
        e0, e1 = k * T, (k + 1) * T
        ts = e0 + sub * T
        C_mean = np.empty((S, 3, 3))
        rot = np.empty(S)
        y1 = np.empty(S)
        for j, times in enumerate(schedules):
            yaw = heading_deg * DEG + rotation_angle(ts, times, ang, dur, alternate)
            C_mean[j] = euler_to_dcm(0.0, 0.0, yaw).mean(axis=0)
            ya, yb = heading_deg * DEG + rotation_angle(np.array([e0, e1]), times, ang, dur, alternate)
            rot[j] = abs(yb - ya) if abs(yb - ya) / T > ap.rotation_detect_deg_s * DEG else 0.0
            y1[j] = yb
        F, Q = model.transition(T, f_n, C_mean, rot)
        _, P = kb.predict_each(zero, P, F, {}, Q)
        _, P = kb.update_direct(zero, P, zero[:, :3], np.diag(R))
        J = heading_gradient(euler_to_dcm(0.0, 0.0, y1))
        t_out[k] = e1
        Pp = P[:, PSI, PSI]
        sig[k] = np.sqrt(np.einsum('si,sij,sj->s', J, Pp, J))
    return t_out, sig


def closed_forms(ap: StrapdownAlignmentParams, t_s: float) -> dict:
    """DESIGN.md §8's limits [rad]: one position ``sigma(e_E) / (Omega cos lat)`` (bias prior and
    instability), and with the bias separated ``N / (Omega cos lat sqrt(T))``."""
    model = FineModel(ap)
    un = float(np.hypot(model.w_ie[0], model.w_ie[1]))
    s = model.grade
    return {'one_position': float(np.hypot(s['gyro_bias'], s['gm_sigma']) / un),
            'white_noise': float(s['arw'] / (un * np.sqrt(t_s)))}


def sigma_at(t, sigma, when: float) -> float:
    """``sigma`` at the first time at or after ``when``."""
    k = min(int(np.searchsorted(t, when - 1e-9)), len(t) - 1)
    return float(sigma[k])


def scenario_limit(params: dict, method: str, t_s: float):
    """The Monte Carlo study's ``--limit`` callable for the strapdown methods (deg, or None)."""
    if method != 'strapdown_kalman':
        return None
    mp = StrapdownParams.from_mapping(params, unknown='ignore')
    ap = StrapdownAlignmentParams.from_mapping(params, unknown='ignore')
    times = tuple(mp.rotation_time_s + j * mp.rotation_period_s for j in range(mp.rotation_count))
    key = (ap, times, mp.rotation_angle_deg, mp.rotation_rate_deg_s, mp.rotation_alternate)
    if key not in _CACHE:
        _CACHE[key] = heading_sigma(ap, times, max(t_s, 900.0), mp.rotation_angle_deg, mp.rotation_rate_deg_s,
                                    mp.rotation_alternate)
    t, s = _CACHE[key]
    return sigma_at(t, s, t_s) / DEG


_CACHE: dict = {}
