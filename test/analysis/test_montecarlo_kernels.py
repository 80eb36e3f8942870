"""The compiled loops (numba) of the platform step/sample and the Kalman update equal
their numpy references bit for bit, through turns, in both directions."""
import dataclasses

import numpy as np
import pytest

from gyrocompass_ros.analysis.study import scenario
from gyrocompass_ros.core import kalman_batch as kb
from gyrocompass_ros.core import platform as pm
from gyrocompass_ros.core.params import PlatformParams

pytestmark = pytest.mark.skipif(pm._rk4_kernel is None or kb._update_kernel is None, reason='numba absent')


def test_compiled_platform_step_and_sample_equal_numpy():
    runs = scenario(PlatformParams(slew_rate_deg_s=20.0, azimuth_free=True), 5, 3)
    runs += scenario(PlatformParams(latitude_deg=-40.0, swing_amplitude_deg=3.0), 4, 4, start=5)
    fast, ref = pm.PlatformModel(runs), pm.PlatformModel(runs)
    for k in range(400):
        if k in (30, 150):                                    # a turn out and a turn back
            assert np.array_equal(fast.command_index(), ref.command_index())
        a, b = fast.sample(), ref._sample_numpy()
        for f in dataclasses.fields(a):
            assert np.array_equal(getattr(a, f.name), getattr(b, f.name)), (k, f.name)
        fast.step()
        ref._step_numpy()
        assert np.array_equal(fast.y, ref.y) and np.array_equal(fast.eps_tilde, ref.eps_tilde), k
    assert ref.position.tolist() == [0] * 9 and np.ptp(ref.y[:, 2]) > 0


@pytest.mark.parametrize('runs, shared', [(7, False), (7, True), (1, False)])
def test_compiled_update_equals_numpy(runs, shared):
    rng = np.random.default_rng(runs + shared)
    n = 14
    L = rng.standard_normal((1 if shared else runs, n, n))
    P = L @ np.swapaxes(L, 1, 2)
    x = rng.standard_normal((runs, n))
    z = rng.standard_normal((runs, 4))
    R = np.diag([1e-12, 2e-12, 1e-2, 3e-2])
    x0, P0 = x.copy(), P.copy()
    xa, Pa = kb.update_direct(x, P, z, R)
    xb, Pb = kb._update_direct_numpy(x, P, z, R)
    assert np.array_equal(xa, xb) and np.array_equal(Pa, Pb)
    assert np.array_equal(x, x0) and np.array_equal(P, P0)          # inputs untouched
