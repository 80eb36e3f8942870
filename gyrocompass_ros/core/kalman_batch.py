"""Kalman predict/update for a batch of independent filters, one covariance per run.

The textbook equations of ``filterpy.kalman.predict`` / ``update``, written over a
leading run axis so the Monte Carlo study steps a thousand filters with a few array
operations.  ``x`` is ``(B, n)``, ``P`` is ``(B, n, n)``, or ``(1, n, n)`` shared by all
runs when the covariance cannot depend on the data (a linear filter whose runs share
the model and the schedule).  With ``B = 1`` this is the ordinary filter;
``test/core/test_kalman_batch.py`` checks it
against filterpy step for step.
"""
from __future__ import annotations

import numpy as np

from . import compiled
from .compiled import kernel
from .linalg import rows, sandwich


def predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray, na: int | None = None):
    """``x = F x``, ``P = F P F^T + Q`` with ``F`` shared by the runs.

    With numba and a covariance per run, one compiled loop over the runs that uses the
    structure of the model's ``F`` (:func:`active_rows`: only its first rows mix the
    states, the others are diagonal), about a quarter of the products of the dense
    ``F P F^T``; equal to :func:`_predict_numpy` to rounding (the dense products sum in
    another order), and the predicted ``P`` is exactly symmetric.  ``na`` is
    ``active_rows(F)`` if the caller has it.  Returns ``x, P``.
    """
    B = P.shape[0]
    na = active_rows(F) if na is None else na
    if not compiled.enabled() or B != x.shape[0] or na < 0 or not _kernel_arrays(x, P):
        return _predict_numpy(x, P, F, Q)
    x_out, P_out = np.empty_like(x), np.empty_like(P)
    _predict_kernel(x, P, np.ascontiguousarray(F), na, np.ascontiguousarray(Q, dtype=float), x_out, P_out)
    return x_out, P_out


def _predict_numpy(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray):
    """:func:`predict` by the dense products (the reference of the compiled one), in a fixed
    order per run (``core.linalg``: no BLAS product over the run axis)."""
    return rows(x, F), sandwich(F, P, Q)


def active_rows(F: np.ndarray) -> int:
    """``na`` such that the rows of ``F`` from ``na`` on are diagonal (-1: ``F`` is not square).

    The models of ``core.kalman_model`` put the states that the dynamics mix first (tilt,
    velocity, Earth rate); the drifts, biases and sensor errors are constant or decay on
    their own, so ``F`` is diagonal below its first 4 (at rest) or 6 (turning) rows.  The
    compiled predictions multiply by the ``na`` dense rows only.
    """
    n = F.shape[0]
    if F.ndim != 2 or F.shape[1] != n:
        return -1
    off = F - np.diag(np.diag(F))
    mixing = np.flatnonzero(np.any(off != 0.0, axis=1))
    return int(mixing[-1]) + 1 if mixing.size else 0


def _kernel_arrays(*arrays) -> bool:
    """The arrays a kernel takes as they are: float64 and C-contiguous."""
    return all(a.dtype == np.float64 and a.flags.c_contiguous for a in arrays)


def _cov_predict_rows_py(P, Fa, na, d, Q, qs, qv, W, out):
    """``out = F P F^T + Q + qs qv qv^T`` for one run; ``F``: rows ``< na`` ``Fa``, the others ``diag(d)``.

    Parameters
    ----------
    P : (n, n)
        Symmetric.
    Fa : (na, n) ; d : (n,)
        The dense rows of ``F`` and its diagonal (used from ``na`` on).
    Q : (n, n) ; qs : float ; qv : (na,)
        Process noise, and a rank-one addition in the dense block (``qs = 0``: none).
    W : (na, n)
        Scratch.
    out : (n, n)
        Filled symmetric.

    Notes
    -----
    In blocks of the dense rows ``a`` and the diagonal ones: ``F P F^T`` is ``Fa P Fa^T``
    (a a), ``(Fa P) D`` (a d) and ``D P D``, so only ``W = Fa P`` costs ``na n^2``; it runs
    as axpys over contiguous rows (which the compiler vectorises), each element summed
    over ``k`` in ascending order as a dot product would.
    """
    n = P.shape[0]
    for i in range(na):                      # W = Fa P
        for j in range(n):
            W[i, j] = 0.0
        for k in range(n):
            f = Fa[i, k]
            for j in range(n):
                W[i, j] += f * P[k, j]
    for i in range(na):                      # the a-a block, W Fa^T, and a-d
        qi = qs * qv[i]
        for j in range(i + 1):
            acc = 0.0
            for k in range(n):
                acc += W[i, k] * Fa[j, k]
            v = acc + (Q[i, j] + qi * qv[j])
            out[i, j] = v
            out[j, i] = v
        for j in range(na, n):
            v = W[i, j] * d[j] + Q[i, j]
            out[i, j] = v
            out[j, i] = v
    for i in range(na, n):
        for j in range(na, i + 1):
            v = d[i] * (0.5 * (P[i, j] + P[j, i])) * d[j] + Q[i, j]     # a non-finite P stays so
            out[i, j] = v
            out[j, i] = v


def _predict_kernel_py(x, P, F, na, Q, x_out, P_out):
    """:func:`predict` for ``x`` (B, n), ``P`` (B, n, n), shared ``F`` and ``Q`` (n, n), into the outputs."""
    B, n = x.shape
    W = np.empty((na, n))
    qv = np.zeros(na)
    d = np.empty(n)
    for i in range(n):
        d[i] = F[i, i]
    for b in range(B):
        for i in range(n):
            acc = 0.0
            if i < na:
                for k in range(n):
                    acc += F[i, k] * x[b, k]
            else:
                acc = d[i] * x[b, i]
            x_out[b, i] = acc
        _cov_predict_rows(P[b], F, na, d, Q, 0.0, qv, W, P_out[b])


def predict_each(x, P, Fb, cols, Q):
    """Predict with a transition of each run's own ``Fb`` ``(B, n, n)``.

    The state moves with the mean, ``x = Fb x``; ``cols`` maps a state index ``j`` to a
    per-run column ``c_j`` ``(B, n)`` added to ``Fb`` for the covariance only (the
    linearised dependence of the next state on state ``j`` through ``Fb`` itself);
    ``Q`` is ``(n, n)`` or ``(B, n, n)``.
    """
    x_next = rows(x, Fb)
    if cols:
        Fb = Fb.copy()
        for j, c in cols.items():
            Fb[:, :, j] += c
    return x_next, sandwich(Fb, P, Q)


def update_direct(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray):
    """Update with measurements of the first ``m`` states (``H = [I 0]``), ``R`` diagonal.

    The measurements are independent, so they are taken one at a time (scalar updates,
    no matrix inverse); the result equals filterpy's joint update.  Returns ``x, P``.
    With numba this is one compiled loop over the runs (:func:`_update_kernel`, the same
    arithmetic in the same order: equal bit for bit); else :func:`_update_direct_numpy`.
    """
    if not compiled.enabled() or P.shape[0] not in (1, x.shape[0]):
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
                for c in range(n):
                    P[p, j, c] -= k[j] * Pi[c]
        for j in range(n):
            for c in range(j, n):
                v = 0.5 * (P[p, j, c] + P[p, c, j])
                P[p, j, c] = v
                P[p, c, j] = v


def _update_gated_kernel_py(x, P, z, r, gate2, force, x_out, P_out, y, S, accepted, finite):
    """:func:`update_gated` of ``x`` (B, n), ``P`` (B, n, n) into the outputs, run by run.

    ``r`` (1 or B, m) are the variances, ``force`` (B, m) bool; ``finite`` (B,) says
    whether the run's updated state and covariance are finite.  Per run, the arithmetic
    of the numpy path in its order (equal bit for bit for finite inputs); a rejected
    measurement leaves the run as it is (numpy adds ``0 * y``, which is the same unless
    ``y`` is not finite).
    """
    B, n = x.shape
    m = z.shape[1]
    Pb = np.empty((n, n))
    Pi = np.empty(n)
    for b in range(B):
        rb = 0 if r.shape[0] == 1 else b
        for j in range(n):
            x_out[b, j] = x[b, j]
            for c in range(n):
                Pb[j, c] = P[b, j, c]
        for i in range(m):
            s = Pb[i, i] + r[rb, i]
            yi = z[b, i] - x_out[b, i]
            ok = yi ** 2 <= gate2 * s or force[b, i]
            y[b, i] = yi
            S[b, i] = s
            accepted[b, i] = ok
            if not ok:
                continue
            for j in range(n):
                Pi[j] = Pb[j, i]
            for j in range(n):
                k = Pi[j] / s
                x_out[b, j] += k * yi
                for c in range(n):
                    Pb[j, c] -= k * Pi[c]
        ok = True
        for j in range(n):
            ok = ok and np.isfinite(x_out[b, j])
            for c in range(j + 1):
                v = 0.5 * (Pb[j, c] + Pb[c, j])
                P_out[b, j, c] = v
                P_out[b, c, j] = v
                ok = ok and np.isfinite(v)
        finite[b] = ok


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
                 force=None, with_finite: bool = False):
    """:func:`update_direct` with an innovation gate on every scalar measurement.

    Measurement ``i`` of run ``b`` is used only if its normalised innovation
    ``|y_i| / sqrt(S_i)`` is within ``gate`` (a Mahalanobis distance, as
    robot_localization's ``*_rejection_threshold``); the scalar updates are
    sequential, so ``sum_i y_i^2 / S_i`` is the joint normalised innovation squared.
    A shared covariance ``(1, n, n)`` becomes one per run when runs disagree on what to
    reject.  ``force`` ``(B, m)`` marks measurements to use whatever their innovation
    (so a filter that has lost its way is not locked out by its own gate).  ``R`` holds
    the measurement variances (the diagonal of ``R``): ``(m,)``, or ``(B, m)`` per run.

    With numba and a covariance per run this is one compiled loop over the runs
    (:func:`_update_gated_kernel`, the numpy path's arithmetic run by run: equal bit for
    bit); a shared covariance takes the numpy path (:func:`_update_gated_numpy`), which
    splits it where the runs disagree.

    Returns
    -------
    x, P : ndarray
        Updated state and covariance.
    y, S : ndarray (B, m)
        Innovations and their variances (sequential, before each scalar update).
    accepted : ndarray (B, m) of bool
    finite : ndarray (B,) of bool, with ``with_finite``
        The run's updated ``x`` and ``P`` are finite.
    """
    B, m = z.shape
    n = P.shape[1]
    Rv = np.atleast_2d(np.asarray(R, float))
    if not compiled.enabled() or P.shape[0] != B or x.shape != (B, n):
        out = _update_gated_numpy(x, P, z, R, gate, force)
        if not with_finite:
            return out
        xo, Po = out[0], out[1]
        finite = (np.all(np.isfinite(xo), axis=1)
                  & np.all(np.isfinite(np.broadcast_to(Po, (B, n, n))), axis=(1, 2)))
        return out + (finite,)
    x = np.ascontiguousarray(x, dtype=float)
    P = np.ascontiguousarray(P, dtype=float)
    force = np.zeros((B, m), bool) if force is None else np.ascontiguousarray(force, dtype=bool)
    x_out, P_out = np.empty_like(x), np.empty_like(P)
    y, S = np.empty((B, m)), np.empty((B, m))
    accepted, finite = np.empty((B, m), bool), np.empty(B, bool)
    _update_gated_kernel(x, P, np.ascontiguousarray(z, dtype=float), np.ascontiguousarray(Rv),
                         float(gate) ** 2, force, x_out, P_out, y, S, accepted, finite)
    return (x_out, P_out, y, S, accepted) + ((finite,) if with_finite else ())


def _update_gated_numpy(x, P, z, R, gate, force=None):
    """:func:`update_gated` in numpy over the run axis (the reference of the compiled one)."""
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


# compiled (core.compiled), each beside the numpy path it replaces
_cov_predict_rows = kernel()(_cov_predict_rows_py)
_predict_kernel = kernel(reference=_predict_numpy)(_predict_kernel_py)
_update_kernel = kernel(reference=_update_direct_numpy)(_update_kernel_py)
_update_gated_kernel = kernel(reference=_update_gated_numpy)(_update_gated_kernel_py)
