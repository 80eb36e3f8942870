"""Rotations of the strapdown code: ZYX Euler angles, skew matrices, quaternions.

``euler_to_dcm(roll, pitch, yaw)`` is ``Rz(yaw) Ry(pitch) Rx(roll)`` (body to NED, as
``pyins.transform.mat_from_rph`` and ``scipy``'s extrinsic ``'xyz'``); ``heading`` is
the yaw of a body-to-NED matrix, clockwise from north.  Quaternions are ``[w, x, y, z]``,
Hamilton, ``q_ab`` rotating b-frame vectors into a (the compiled integrator's are in
``core.strapdown.integrate``).
"""
from __future__ import annotations

import numpy as np


def euler_to_dcm(roll, pitch, yaw) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` [rad], shape ``broadcast(roll, pitch, yaw).shape + (3, 3)``."""
    r, p, y = np.broadcast_arrays(np.asarray(roll, float), np.asarray(pitch, float), np.asarray(yaw, float))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    C = np.empty(r.shape + (3, 3))
    C[..., 0, 0] = cy * cp
    C[..., 0, 1] = cy * sp * sr - sy * cr
    C[..., 0, 2] = cy * sp * cr + sy * sr
    C[..., 1, 0] = sy * cp
    C[..., 1, 1] = sy * sp * sr + cy * cr
    C[..., 1, 2] = sy * sp * cr - cy * sr
    C[..., 2, 0] = -sp
    C[..., 2, 1] = cp * sr
    C[..., 2, 2] = cp * cr
    return C


def heading(C) -> np.ndarray:
    """Yaw of body-to-NED ``C`` (..., 3, 3), clockwise from north in [0, 2 pi)."""
    C = np.asarray(C)
    return np.mod(np.arctan2(C[..., 1, 0], C[..., 0, 0]), 2.0 * np.pi)


def heading_gradient(C) -> np.ndarray:
    """``d heading / d psi`` (..., 3) for ``C_true = (I + [psi x]) C``: the heading error
    ``heading(C) - heading(C_true)`` is ``-gradient . psi`` to first order."""
    C = np.asarray(C)
    c00, c10, c20 = C[..., 0, 0], C[..., 1, 0], C[..., 2, 0]
    h2 = c00 ** 2 + c10 ** 2
    return np.stack([-c00 * c20 / h2, -c10 * c20 / h2, np.ones_like(h2)], axis=-1)


def skew(v) -> np.ndarray:
    """``[v x]`` (..., 3, 3)."""
    v = np.asarray(v, float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def axis_angle(axis, angle) -> np.ndarray:
    """Rotation by ``angle`` [rad] (...,) about the unit ``axis`` (..., 3) (Rodrigues), (..., 3, 3)."""
    axis = np.asarray(axis, float)
    angle = np.asarray(angle, float)[..., None, None]
    K = skew(axis)
    from .integrate import mm3
    KK = mm3(K.reshape(-1, 3, 3), K.reshape(-1, 3, 3)).reshape(K.shape)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * KK


def rotvec_to_dcm(phi) -> np.ndarray:
    """``exp([phi x])`` (..., 3, 3)."""
    phi = np.asarray(phi, float)
    a = np.sqrt(phi[..., 0] ** 2 + phi[..., 1] ** 2 + phi[..., 2] ** 2)
    safe = np.where(a > 0, a, 1.0)
    return axis_angle(phi / safe[..., None], a)
