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
        np.testing.assert_allclose(Pb[i], Pi, rtol=0, atol=1e-7 * np.abs(Pi).max())   # standard vs Joseph form: rounding
