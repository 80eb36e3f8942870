"""Kalman predict/update for a batch of independent filters, one covariance per run.

The textbook equations of ``filterpy.kalman.predict`` / ``update`` (Joseph form),
written over a leading run axis so the Monte Carlo study steps a thousand filters with
a few array operations.  ``x`` is ``(B, n)``, ``P`` is ``(B, n, n)``; ``F`` and ``Q`` are
``(n, n)`` (shared) or ``(B, n, n)`` (per run).  With ``B = 1`` this is the ordinary
filter; ``test/test_kalman_batch.py`` checks it against filterpy step for step.
"""
from __future__ import annotations

import numpy as np


def predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray):
    """``x = F x``, ``P = F P F^T + Q`` for every run."""
    x = np.einsum('...ij,...j->...i', F, x)
    P = F @ P @ np.swapaxes(F, -1, -2) + Q
    return x, P


def update_direct(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray):
    """Update with measurements of the first ``m`` states (``H = [I 0]``), Joseph form.

    Returns ``x, P, y, S`` with the innovation ``y`` (B, m) and its covariance ``S``
    (B, m, m), e.g. for consistency checks.
    """
    m = z.shape[-1]
    y = z - x[:, :m]
    S = P[:, :m, :m] + R
    K = P[:, :, :m] @ np.linalg.inv(S)                       # (B, n, m)
    x = x + np.einsum('bij,bj->bi', K, y)
    n = x.shape[-1]
    I_KH = np.broadcast_to(np.eye(n), P.shape).copy()
    I_KH[:, :, :m] -= K
    P = I_KH @ P @ np.swapaxes(I_KH, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
    return x, P, y, S
