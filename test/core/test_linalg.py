"""core.linalg: the fixed-order products and expm against numpy/scipy, and their kernels
against their plain Python loops (bit for bit)."""
import numpy as np
import pytest
from scipy.linalg import expm as scipy_expm

from gyrocompass_ros.core import kalman_model as km
from gyrocompass_ros.core import linalg as la
from gyrocompass_ros.core.params import AlignmentParams


def _model_matrices():
    """The Van Loan blocks the filters discretise, over the steps and gaps they meet."""
    for two in (False, True):
        p = AlignmentParams(method='kalman_two_position' if two else 'kalman')
        n = km.N_TWO_POSITION if two else km.N_STATE
        A = km.state_matrix(p, 'consistent', chi_rate=0.17 if two else 0.0, n=n)
        Qc = km.process_noise_density(p, A.shape[0])
        for h in (0.01, 0.5, 1.0, 7.5, 120.0):
            M = np.zeros((2 * A.shape[0],) * 2)
            k = A.shape[0]
            M[:k, :k], M[:k, k:], M[k:, k:] = -A, Qc, A.T
            yield f'{"two" if two else "one"}-{h}', M * h


@pytest.mark.parametrize('name, M', list(_model_matrices()))
def test_expm_agrees_with_scipy_on_the_models(name, M):
    want = scipy_expm(M)
    got = la.expm(M)
    scale = np.abs(want).max(axis=1, keepdims=True) + np.abs(want).max(axis=0, keepdims=True)
    assert np.all(np.abs(got - want) <= 3e-14 * scale), name     # scipy is within 1e-14 of exact


def test_expm_closed_forms():
    assert np.array_equal(la.expm(np.zeros((3, 3))), np.eye(3))
    w = 2.5                                                   # a rotation: [[cos, -sin], [sin, cos]]
    R = la.expm(np.array([[0.0, -w], [w, 0.0]]))
    np.testing.assert_allclose(R, [[np.cos(w), -np.sin(w)], [np.sin(w), np.cos(w)]], atol=1e-14)
    N = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])   # nilpotent: I + N + N^2/2
    assert np.array_equal(la.expm(N), np.eye(3) + N + N @ N / 2)
    assert np.isnan(la.expm(np.array([[np.inf]]))).all()
    with pytest.raises(ValueError):
        la.expm(np.ones((2, 3)))


def test_kernels_equal_their_python_loops():
    rng = np.random.default_rng(1)
    A, B = rng.standard_normal((5, 7)), rng.standard_normal((7, 4))
    out, ref = np.empty((5, 4)), np.empty((5, 4))
    la._matmul_kernel(A, B, out)
    la._matmul_kernel.py_func(A, B, ref)
    assert np.array_equal(out, ref)
    np.testing.assert_allclose(la.matmul(A, B), A @ B, rtol=1e-13, atol=1e-14)
    M = rng.standard_normal((6, 6))
    X = rng.standard_normal((6, 2))
    np.testing.assert_allclose(la.solve(M, X), np.linalg.solve(M, X), rtol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        la.solve(np.zeros((2, 2)), np.ones(2))
    B = np.array([[1.0, 1e6, 0.0], [1e-6, 2.0, 3e5], [0.0, 1e-5, 3.0]])    # badly scaled, as the models
    Bc, d, Br, dr = B.copy(), np.ones(3), B.copy(), np.ones(3)
    la._balance_kernel(Bc, d)
    la._balance_kernel.py_func(Br, dr)
    assert np.array_equal(Bc, Br) and np.array_equal(d, dr)
    assert np.all(np.log2(d) == np.round(np.log2(d)))                       # powers of two: exact
    assert np.array_equal(Bc * d[:, None] / d[None, :], B)                   # a similarity, undone exactly
    assert np.abs(Bc).sum(axis=0).max() < 1e-3 * np.abs(B).sum(axis=0).max()
    x, J = rng.standard_normal((3, 7)), rng.standard_normal((3, 4, 7))
    P = rng.standard_normal((3, 7, 7))
    o1, r1 = np.empty((3, 4)), np.empty((3, 4))
    la._rows_kernel(x, J, o1)
    la._rows_kernel.py_func(x, J, r1)
    o2, r2 = np.empty((3, 4, 4)), np.empty((3, 4, 4))
    la._sandwich_kernel(J, P, np.eye(4)[None], o2)
    la._sandwich_kernel.py_func(J, P, np.eye(4)[None], r2)
    assert np.array_equal(o1, r1) and np.array_equal(o2, r2)
