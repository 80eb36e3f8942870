"""The batched Kalman equations against filterpy's, step for step."""
import numpy as np
from filterpy.kalman import predict as fp_predict
from filterpy.kalman import update as fp_update

from gyrocompass_ros.core import kalman_batch as kb
from gyrocompass_ros.core import kalman_model as km
from gyrocompass_ros.core.params import AlignmentParams


def test_predict_update_match_filterpy():
    rng = np.random.default_rng(7)
    p = AlignmentParams()
    F, Q = km.transition(p, 'consistent')
    R = km.measurement_noise(p)
    H = km.measurement_matrix()
    B, n = 5, km.N_STATE
    x = rng.standard_normal((B, n)) * 1e-3
    L = rng.standard_normal((B, n, n)) * 1e-3
    P = L @ np.swapaxes(L, 1, 2) + np.eye(n) * 1e-6
    z = rng.standard_normal((B, km.N_MEAS)) * 1e-3
    xb, Pb = kb.predict(x, P, F, Q)
    xb, Pb = kb.update_direct(xb, Pb, z, R)
    for i in range(B):
        xi, Pi = fp_predict(x[i], P[i], F, Q)
        xi, Pi = fp_update(xi, Pi, z[i], R, H)
        np.testing.assert_allclose(xb[i], xi, rtol=1e-9, atol=1e-15)
        # standard vs Joseph form: rounding
        np.testing.assert_allclose(Pb[i], Pi, rtol=0, atol=1e-7 * np.abs(Pi).max())


def test_gated_update_is_the_direct_update_when_nothing_is_gated_and_skips_what_is():
    """update_gated = update_direct with a wide gate; a gated measurement changes nothing;
    a shared covariance splits per run only where the runs differ; per-run R is honoured."""
    from gyrocompass_ros.core import kalman_batch as kb
    rng = np.random.default_rng(4)
    n, m, B = 6, 4, 3
    A = rng.standard_normal((n, n))
    P1 = (A @ A.T + n * np.eye(n))[None]
    x = rng.standard_normal((B, n))
    z = x[:, :m] + 0.1 * rng.standard_normal((B, m))
    R = np.full(m, 0.5)
    xd, Pd = kb.update_direct(x, np.broadcast_to(P1, (B, n, n)).copy(), z, np.diag(R))
    xg, Pg, y, S, ok = kb.update_gated(x, P1.copy(), z, R, gate=1e6)
    assert ok.all() and Pg.shape[0] == 1
    np.testing.assert_allclose(xg, xd, atol=1e-12)
    np.testing.assert_allclose(np.broadcast_to(Pg, Pd.shape), Pd, atol=1e-12)
    z2 = z.copy()
    z2[1, 0] += 1e3                                   # run 1's first measurement is an outlier
    xo, Po, _, _, ok = kb.update_gated(x, P1.copy(), z2, R, gate=5.0)
    assert not ok[1, 0] and ok[0].all() and ok[2].all() and Po.shape[0] == B
    np.testing.assert_allclose(xo[[0, 2]], xd[[0, 2]], atol=1e-12)
    Rb = np.tile(R, (B, 1))
    Rb[2] *= 4.0
    xr, Pr, _, _, _ = kb.update_gated(x, P1.copy(), z, Rb, gate=1e6)
    one, _ = kb.update_direct(x[2:], P1.copy(), z[2:], np.diag(Rb[2]))
    np.testing.assert_allclose(xr[2], one[0], atol=1e-12)
