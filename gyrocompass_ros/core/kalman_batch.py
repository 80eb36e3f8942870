"""Kalman predict/update for a batch of independent filters, one covariance per run.

The textbook equations of ``filterpy.kalman.predict`` / ``update``, written over a
leading run axis so the Monte Carlo study steps a thousand filters with a few array
operations.  ``x`` is ``(B, n)``, ``P`` is ``(B, n, n)``, or ``(1, n, n)`` shared by all
runs when the covariance cannot depend on the data (a linear filter whose runs share
the model and the schedule).  With ``B = 1`` this is the ordinary filter; ``test/test_kalman_batch.py`` checks it
against filterpy step for step.
"""
from __future__ import annotations

import numpy as np


def predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray):
    """``x = F x``, ``P = F P F^T + Q`` with ``F`` shared by the runs."""
    B, n, _ = P.shape
    PF = (P.reshape(B * n, n) @ F.T).reshape(B, n, n)          # P F^T: one product for all runs
    return x @ F.T, F @ PF + Q


def predict_each(x, P, Fb, cols, Q):
    """Predict with a transition of each run's own ``Fb`` ``(B, n, n)``.

    The state moves with the mean, ``x = Fb x``; ``cols`` maps a state index ``j`` to a
    per-run column ``c_j`` ``(B, n)`` added to ``Fb`` for the covariance only (the
    linearised dependence of the next state on state ``j`` through ``Fb`` itself);
    ``Q`` is ``(n, n)`` or ``(B, n, n)``.
    """
    x_next = np.einsum('bij,bj->bi', Fb, x)
    if cols:
        Fb = Fb.copy()
        for j, c in cols.items():
            Fb[:, :, j] += c
    return x_next, (Fb @ P) @ np.ascontiguousarray(np.swapaxes(Fb, 1, 2)) + Q


def update_direct(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray):
    """Update with measurements of the first ``m`` states (``H = [I 0]``), ``R`` diagonal.

    The measurements are independent, so they are taken one at a time (scalar updates,
    no matrix inverse); the result equals filterpy's joint update.  Returns ``x, P``.
    With numba this is one compiled loop over the runs (:func:`_update_kernel`, the same
    arithmetic in the same order: equal bit for bit); else :func:`_update_direct_numpy`.
    """
    if _update_kernel is None or P.shape[0] not in (1, x.shape[0]):
        return _update_direct_numpy(x, P, z, R)
    x = np.array(x, dtype=float, order='C')          # copies: the caller's arrays stay as they were
    Pn = np.array(P, dtype=float, order='C')
    _update_kernel(x, Pn, np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(np.diag(R), dtype=float))
    return x, Pn


def _update_kernel_py(x, P, z, r):
    """In place: scalar updates of ``x`` (B, n), ``P`` (B or 1, n, n) by ``z`` (B, m), then ``(P + P^T) / 2``.

    A shared covariance (``P.shape[0] == 1``, the linear filters) is updated once and its
    gain applied to every run's state, as the numpy broadcast does.
    """
    B, n = x.shape
    nP = P.shape[0]
    m = r.shape[0]
    Pi = np.empty(n)
    k = np.empty(n)
    for p in range(nP):
        for i in range(m):
            for j in range(n):
                Pi[j] = P[p, j, i]
            d = Pi[i] + r[i]
            for j in range(n):
                k[j] = Pi[j] / d
            runs = range(B) if nP == 1 else range(p, p + 1)
            for b in runs:
                innov = z[b, i] - x[b, i]
                for j in range(n):
                    x[b, j] += k[j] * innov
            for j in range(n):
                for l in range(n):
                    P[p, j, l] -= k[j] * Pi[l]
        for j in range(n):
            for l in range(j, n):
                v = 0.5 * (P[p, j, l] + P[p, l, j])
                P[p, j, l] = v
                P[p, l, j] = v


try:
    from numba import njit as _njit
    _update_kernel = _njit(cache=True, nogil=True)(_update_kernel_py)
except ImportError:                    # pragma: no cover - numba is pinned in requirements.txt
    _update_kernel = None


def _update_direct_numpy(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray):
    """:func:`update_direct` in numpy over the run axis (the reference of the compiled one)."""
    x = x.copy()
    P = P.copy()
    for i, r in enumerate(np.diag(R)):
        Pi = P[:, :, i]                                       # P H_i^T, (B, n)
        k = Pi / (Pi[:, i] + r)[:, None]                       # gain, (B, n)
        x += k * (z[:, i] - x[:, i])[:, None]
        P -= k[:, :, None] * Pi[:, None, :]
    return x, 0.5 * (P + np.swapaxes(P, 1, 2))


def update_gated(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, gate: float,
                 force=None):
    """:func:`update_direct` with an innovation gate on every scalar measurement.

    Measurement ``i`` of run ``b`` is used only if its normalised innovation
    ``|y_i| / sqrt(S_i)`` is within ``gate`` (a Mahalanobis distance, as
    robot_localization's ``*_rejection_threshold``); the scalar updates are
    sequential, so ``sum_i y_i^2 / S_i`` is the joint normalised innovation squared.
    A shared covariance ``(1, n, n)`` becomes one per run when runs disagree on what to
    reject.  ``force`` ``(B, m)`` marks measurements to use whatever their innovation
    (so a filter that has lost its way is not locked out by its own gate).  ``R`` holds
    the measurement variances (the diagonal of ``R``): ``(m,)``, or ``(B, m)`` per run.

    Returns
    -------
    x, P : ndarray
        Updated state and covariance.
    y, S : ndarray (B, m)
        Innovations and their variances (sequential, before each scalar update).
    accepted : ndarray (B, m) of bool
    """
    B, m = z.shape
    n = P.shape[1]
    x = x.copy()
    P = P.copy()
    y = np.empty((B, m))
    S = np.empty((B, m))
    accepted = np.empty((B, m), bool)
    Rv = np.atleast_2d(np.asarray(R, float))
    if P.shape[0] != B and Rv.shape[0] == B and not np.all(Rv == Rv[:1]):
        P = np.broadcast_to(P, (B, n, n)).copy()              # runs' noise differs: split P
    for i in range(m):
        r = Rv[:, i]
        s = P[:, i, i] + r                                     # (runs,)
        yi = z[:, i] - x[:, i]
        ok = yi ** 2 <= gate ** 2 * s
        if force is not None:
            ok = ok | force[:, i]
        if P.shape[0] != B and ok.any() and not ok.all():      # runs disagree: split P
            P = np.broadcast_to(P, (B, n, n)).copy()
        y[:, i], S[:, i], accepted[:, i] = yi, s, ok
        if not ok.any():
            continue
        Pi = P[:, :, i]                                        # P H_i^T, (runs, n)
        k = Pi / s[:, None] if P.shape[0] == s.shape[0] else Pi / s[0]
        if not ok.all():
            k = k * ok[:, None]
        x += k * yi[:, None]
        P -= k[:, :, None] * Pi[:, None, :]
    return x, 0.5 * (P + np.swapaxes(P, 1, 2)), y, S, accepted
