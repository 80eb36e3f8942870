"""Small dense linear algebra whose rounding depends on its inputs alone.

A BLAS product blocks its loops and fuses multiply-adds by the shapes it is given and
by the kernel the CPU selects: OpenBLAS's Haswell kernel put a run 1e-13 apart in a
chunk of 5 runs and in one of 12, and ``scipy.linalg.expm`` differs between kernels in
the last bits, which double gyrocompassing's fit carried to 5e-9 of its heading error.
A Monte Carlo study promises the same runs whatever the chunking, the engine and the
machine, so every product that a run's numbers go through is summed here in a fixed
order: each entry over ``k`` ascending, as a dot product is written.  The loops are
compiled with numba (no fast-math, so no reassociation and no fused multiply-add).

* :func:`rows` -- ``x M^T`` per run (a batch of states through a shared or per-run matrix);
* :func:`sandwich` -- ``J P J^T + Q`` per run, exactly symmetric; :func:`quadratic` --
  ``J C J^T`` of a gradient per run;
* :func:`matmul`, :func:`solve` and :func:`expm` -- for the model matrices (transitions,
  Van Loan).
"""
from __future__ import annotations

import numpy as np

from .compiled import kernel


def rows(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``x M^T`` run by run: ``x`` (B, n), ``M`` (m, n) shared or (B, m, n) per run -> (B, m)."""
    x = np.ascontiguousarray(x, dtype=float)
    M3 = np.ascontiguousarray(M, dtype=float).reshape((-1,) + np.shape(M)[-2:])
    out = np.empty((x.shape[0], M3.shape[1]))
    _rows_kernel(x, M3, out)
    return out


def sandwich(J: np.ndarray, P: np.ndarray, Q: np.ndarray | None = None) -> np.ndarray:
    """``J P J^T (+ Q)`` run by run; exactly symmetric (the lower triangle, mirrored).

    ``J`` is (m, n) shared or (B, m, n) per run, ``P`` (n, n) or (1 or B, n, n), ``Q``
    (m, m) or (1 or B, m, m); the result is (B, m, m), or (1, m, m) when none of them
    has a run axis longer than one.
    """
    J3 = np.ascontiguousarray(J, dtype=float).reshape((-1,) + np.shape(J)[-2:])
    P3 = np.ascontiguousarray(P, dtype=float).reshape((-1,) + np.shape(P)[-2:])
    m = J3.shape[1]
    Q3 = np.zeros((1, m, m)) if Q is None else np.ascontiguousarray(Q, dtype=float).reshape(-1, m, m)
    out = np.empty((max(J3.shape[0], P3.shape[0], Q3.shape[0]), m, m))
    _sandwich_kernel(J3, P3, Q3, out)
    return out


def quadratic(J: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``J C J^T`` per run for a gradient ``J`` (B, m) and ``C`` (m, m) or (1 or B, m, m) -> (B,).

    Elementwise over the runs, summed in a fixed order (``einsum`` picks its loops by the
    operands' strides, which a broadcast covariance changes).
    """
    J = np.asarray(J, float)
    C = np.asarray(C, float)
    C = C[None] if C.ndim == 2 else C
    out = np.zeros(J.shape[0])
    for i in range(J.shape[1]):
        row = np.zeros(J.shape[0])
        for j in range(J.shape[1]):
            row = row + C[:, i, j] * J[:, j]
        out = out + J[:, i] * row
    return out


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A B`` of two matrices."""
    A = np.ascontiguousarray(A, dtype=float)
    B = np.ascontiguousarray(B, dtype=float)
    out = np.empty((A.shape[0], B.shape[1]))
    _matmul_kernel(A, B, out)
    return out


def solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A^-1 B`` by Gaussian elimination with partial pivoting (``B`` (n,) or (n, p))."""
    A = np.array(A, dtype=float, order='C')
    X = np.array(B, dtype=float, order='C').reshape(A.shape[0], -1)
    if not _lu_solve_kernel(A, X):
        raise np.linalg.LinAlgError('singular matrix')
    return X.reshape(np.shape(B))


# Pade approximant of degree 13 (Higham 2005, the algorithm of scipy.linalg.expm)
_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def expm(A: np.ndarray) -> np.ndarray:
    """The matrix exponential: balancing, then scaling and squaring of the degree-13 Pade
    approximant (Higham 2005, as ``scipy.linalg.expm``).

    The models mix units (tilt in rad, velocity in m/s, ``k_n`` 2e5 m/s), so ``A``'s
    norm is far above its spectral radius and plain scaling would square twenty times,
    losing 1e-11 to 1e-9.  ``A`` is first balanced by a diagonal similarity of powers of
    two (exact: ``expm(A) = D expm(D^-1 A D) D^-1``), then scaled by ``2^-s`` to a
    1-norm of at most ``theta_13 = 5.37``; the approximant ``(V - U)^-1 (V + U)`` is
    formed with :func:`matmul` and :func:`solve` and squared ``s`` times.  Within
    1e-15 of each entry's row and column scale of a 40-digit reference on the models
    here, as scipy's (``test/core/test_linalg.py``).
    """
    A = np.ascontiguousarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f'expm needs a square matrix, got shape {A.shape}')
    if not np.all(np.isfinite(A)):
        return np.full_like(A, np.nan)
    n = A.shape[0]
    X = A.copy()
    d = np.ones(n)
    _balance_kernel(X, d)
    norm = float(np.max(np.sum(np.abs(X), axis=0))) if n else 0.0
    s = max(0, int(np.ceil(np.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    X /= 2.0 ** s
    b = _PADE13
    eye = np.eye(n)
    X2 = matmul(X, X)
    X4 = matmul(X2, X2)
    X6 = matmul(X4, X2)
    U = matmul(X, matmul(X6, b[13] * X6 + b[11] * X4 + b[9] * X2)
               + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * eye)
    V = matmul(X6, b[12] * X6 + b[10] * X4 + b[8] * X2) + b[6] * X6 + b[4] * X4 + b[2] * X2 + b[0] * eye
    E = solve(V - U, V + U)
    for _ in range(s):
        E = matmul(E, E)
    return E * d[:, None] / d[None, :]


# ---------------------------------------------------------------------- kernels
# Compiled (core.compiled); these loops are the implementation: their BLAS equivalent
# would round by the kernel OpenBLAS picks, so they have no numpy reference.
@kernel()
def _matmul_kernel(A, B, out):
    """``out = A B``, each entry summed over ``k`` ascending (axpys along the rows of ``B``)."""
    m, n = A.shape
    p = B.shape[1]
    for i in range(m):
        for j in range(p):
            out[i, j] = 0.0
        for k in range(n):
            a = A[i, k]
            for j in range(p):
                out[i, j] += a * B[k, j]


@kernel()
def _rows_kernel(x, M, out):
    """``out[b] = M[b or 0] x[b]``."""
    B, n = x.shape
    m = M.shape[1]
    for b in range(B):
        Mb = M[0] if M.shape[0] == 1 else M[b]
        for i in range(m):
            acc = 0.0
            for k in range(n):
                acc += Mb[i, k] * x[b, k]
            out[b, i] = acc


@kernel()
def _sandwich_kernel(J, P, Q, out):
    """``out[b] = J[b] P[b] J[b]^T + Q[b]`` (a run axis of length 1 broadcasts)."""
    m, n = J.shape[1], J.shape[2]
    W = np.empty((m, n))
    for b in range(out.shape[0]):
        Jb = J[0] if J.shape[0] == 1 else J[b]
        Pb = P[0] if P.shape[0] == 1 else P[b]
        Qb = Q[0] if Q.shape[0] == 1 else Q[b]
        _matmul_kernel(Jb, Pb, W)
        for i in range(m):                      # W J^T + Q, lower triangle
            for j in range(i + 1):
                acc = 0.0
                for k in range(n):
                    acc += W[i, k] * Jb[j, k]
                v = acc + Qb[i, j]
                out[b, i, j] = v
                out[b, j, i] = v


@kernel()
def _balance_kernel(A, d):
    """In place: ``A = D^-1 A D`` with ``D = diag(d)`` of powers of two, the off-diagonal
    row and column sums of each index brought within a factor of two (Parlett and
    Reinsch, as LAPACK's ``gebal`` without permutations)."""
    n = A.shape[0]
    for _ in range(100):
        done = True
        for i in range(n):
            c = 0.0
            r = 0.0
            for j in range(n):
                if j != i:
                    c += abs(A[j, i])
                    r += abs(A[i, j])
            if c == 0.0 or r == 0.0:
                continue
            total = c + r
            f = 1.0
            while c < r / 2.0:
                c *= 2.0
                r /= 2.0
                f *= 2.0
            while c >= 2.0 * r:
                c /= 2.0
                r *= 2.0
                f /= 2.0
            if c + r < 0.95 * total:
                done = False
                d[i] *= f
                for j in range(n):
                    A[j, i] *= f
                    A[i, j] /= f
        if done:
            break


@kernel()
def _lu_solve_kernel(A, X):
    """In place: ``X = A^-1 X`` by elimination with partial pivoting (``A`` is overwritten).

    Returns False if a pivot is zero.
    """
    n = A.shape[0]
    p = X.shape[1]
    for c in range(n):
        r = c
        for i in range(c + 1, n):
            if abs(A[i, c]) > abs(A[r, c]):
                r = i
        if A[r, c] == 0.0:
            return False
        if r != c:
            for j in range(n):
                A[c, j], A[r, j] = A[r, j], A[c, j]
            for j in range(p):
                X[c, j], X[r, j] = X[r, j], X[c, j]
        for i in range(c + 1, n):
            f = A[i, c] / A[c, c]
            for j in range(c + 1, n):
                A[i, j] -= f * A[c, j]
            A[i, c] = 0.0
            for j in range(p):
                X[i, j] -= f * X[c, j]
    for c in range(n - 1, -1, -1):
        for j in range(p):
            acc = X[c, j]
            for k in range(c + 1, n):
                acc -= A[c, k] * X[k, j]
            X[c, j] = acc / A[c, c]
    return True
