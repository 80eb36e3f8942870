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


# ---------------------------------------------------------------------- compiled kernels
# The compiled paths (numba) against their numpy references.  The predictions sum their
# products in another order (and keep P exactly symmetric), so they agree to rounding;
# the gated update does the numpy arithmetic run by run and agrees bit for bit.
import copy  # noqa: E402
import dataclasses  # noqa: E402
from collections import Counter  # noqa: E402

import pytest  # noqa: E402

from gyrocompass_ros.analysis.montecarlo.runs import scenario  # noqa: E402
from gyrocompass_ros.core.estimators import kalman as es  # noqa: E402
from gyrocompass_ros.core.estimators import make_estimator  # noqa: E402
from gyrocompass_ros.core.params import PlatformParams  # noqa: E402
from gyrocompass_ros.core.platform import PlatformModel  # noqa: E402

from gyrocompass_ros.core import compiled as cc  # noqa: E402
from gyrocompass_ros.core.estimators import kalman_turning as kt  # noqa: E402

compiled = pytest.mark.skipif(not cc.HAVE_NUMBA, reason='numba absent')


def _random_batch(rng, B, n):
    L = rng.standard_normal((B, n, n)) * 1e-3
    return rng.standard_normal((B, n)) * 1e-3, L @ np.swapaxes(L, 1, 2) + np.eye(n) * 1e-9


def _close(a, b, rtol=1e-12):
    """Equal to ``rtol`` of the largest magnitude (elements near zero are sums that cancel).

    Runs (the leading axis) with a non-finite element must be the same in both; their
    values are not compared (where the NaN spreads depends on the order of the sums).
    """
    bad_a = ~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1)
    bad_b = ~np.isfinite(b).reshape(b.shape[0], -1).all(axis=1)
    assert np.array_equal(bad_a, bad_b)
    a, b = a[~bad_b], b[~bad_b]
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * max(np.abs(b).max(initial=0.0), 1e-300))


@compiled
@pytest.mark.parametrize('n, rate', [(10, 0.0), (10, 0.05), (15, 0.0), (15, 0.05)])
def test_compiled_predict_equals_numpy(n, rate):
    """At rest F mixes 4 rows, turning 6; the result is symmetric and the inputs untouched."""
    rng = np.random.default_rng(n + int(rate * 100))
    F, Q = km.transition(AlignmentParams(), 'consistent', rate, n=n)
    assert kb.active_rows(F) == (6 if rate else 4)
    x, P = _random_batch(rng, 9, n)
    x0, P0 = x.copy(), P.copy()
    xa, Pa = kb.predict(x, P, F, Q)
    xb, Pb = kb._predict_numpy(x, P, F, Q)
    _close(xa, xb)
    _close(Pa, Pb)
    assert np.array_equal(Pa, np.swapaxes(Pa, 1, 2))
    assert np.array_equal(x, x0) and np.array_equal(P, P0)
    assert kb.active_rows(np.ones((3, 3))) == 3 and kb.active_rows(np.eye(4)) == 0


@compiled
@pytest.mark.parametrize('shared_r', [True, False])
def test_compiled_gated_update_equals_numpy_bit_for_bit(shared_r):
    """Outliers gated, some forced through, per-run or shared variances; the finite flags."""
    rng = np.random.default_rng(3 + shared_r)
    B, n = 12, 15
    x, P = _random_batch(rng, B, n)
    z = x[:, :4] + 1e-3 * rng.standard_normal((B, 4))
    z[2, 0] += 1.0                                     # outliers: gated unless forced
    z[5, 3] += 1.0
    z[7, 1] += 1.0
    force = np.zeros((B, 4), bool)
    force[7, 1] = True
    R = np.full(4, 1e-6) if shared_r else np.abs(rng.standard_normal((B, 4))) * 1e-6
    P[9, 3, 3] = np.inf                                # a lost run
    x0, P0 = x.copy(), P.copy()
    got = kb.update_gated(x, P, z, R, 5.0, force, with_finite=True)
    with np.errstate(invalid='ignore'):
        want = kb._update_gated_numpy(x, P, z, R, 5.0, force)
    for a, b in zip(got[:5], want):
        assert np.array_equal(a, b, equal_nan=True)
    ok = got[4]
    assert not ok[2, 0] and not ok[5, 3] and ok[7, 1] and ok.sum() >= B * 4 - 4
    assert got[5].tolist() == [b != 9 for b in range(B)]
    assert np.array_equal(x, x0) and np.array_equal(P, P0, equal_nan=True)


@compiled
def test_two_position_rotation_rows_are_those_of_rotations():
    E, dT = np.empty((kt.N_TURN_ROWS, 15)), np.empty((kt.N_TURN_ROWS, 15))
    for angle in (0.3, -2.0, 1e-5, np.pi):
        kt._rotation_rows(angle, 17.0, E, dT)
        T, dTr = kt.rotations(np.array([angle]), 17.0, 15)
        np.testing.assert_allclose(E + np.eye(15)[:kt.N_TURN_ROWS], T[0, :kt.N_TURN_ROWS], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(dT, dTr[0, :kt.N_TURN_ROWS])
        assert np.array_equal(T[0, kt.N_TURN_ROWS:], np.eye(15)[kt.N_TURN_ROWS:]) and not dTr[0, 6:].any()


@compiled
@pytest.mark.parametrize('method', ['kalman_two_position', 'kalman'])
def test_compiled_filter_equals_numpy_through_turn_gap_outlier_and_restart(monkeypatch, method):
    """Every compiled predict and update of a filter run equals the numpy path's from the same inputs.

    A batch of runs with random headings through the paper's turn, with gaps in the input
    (in the turn and at rest), an outlier in one run's tilt (gated) and a lost run (restarted alone).
    Each predict agrees to 1e-12, each update, monitor and published estimate bit for
    bit; a filter run on the numpy
    paths throughout agrees with the compiled one to 1e-9 (the update turns the
    rounding of a large predicted covariance into relative differences of the small
    updated one, ~1e-11 per step, as another order of the numpy products does).
    """
    p = AlignmentParams(index_time_s=20.0)
    B = 6
    model = PlatformModel(scenario(PlatformParams(), B, 5))
    fast, ref = make_estimator(p, B, method), make_estimator(p, B, method)
    checked = Counter()
    two_position, predict, update = kt.two_position_predict, kb.predict, kb.update_gated

    def two_position_checked(*args):
        out = two_position(*args)
        x, P, F, Q, na, dt, fraction = args[:7]
        assert na == kb.active_rows(F)
        want = kt.predict_numpy(x, P, F, Q, *args[5:])
        _close(out[0], want[0])
        _close(out[1], want[1])
        checked['predict'] += 1
        checked['turning'] += bool(fraction)
        return out

    def predict_checked(x, P, F, Q, na=None):
        assert na == kb.active_rows(F)
        out, want = predict(x, P, F, Q, na), kb._predict_numpy(x, P, F, Q)
        _close(out[0], want[0])
        _close(out[1], want[1])
        checked['predict'] += 1
        return out

    def update_checked(x, P, z, R, gate, force=None, with_finite=False):
        out = update(x, P, z, R, gate, force, with_finite)
        if P.shape[0] == x.shape[0]:
            with np.errstate(invalid='ignore'):
                want = kb._update_gated_numpy(x, P, z, R, gate, force)
            lost = ~np.isfinite(want[1]).all(axis=(1, 2))    # numpy spreads a NaN run's NaN to its x
            assert np.array_equal(out[5], ~lost)
            assert all(np.array_equal(a[~lost], b[~lost]) for a, b in zip(out, want))
            checked['update'] += 1
            checked['rejected'] += int((~out[4]).sum())
        return out

    publish, monitor = es.KalmanEstimator._publish_estimate, es.KalmanEstimator._monitor
    published = ('platform_azimuth', 'azimuth_sigma', 'drift', 'drift_sigma', 'time_aligned', 'phase')
    monitored = ('inconsistent', '_bad_since', 'inflation', '_nis_window', '_rej_window', '_monitor_n')

    def checked_against_numpy(method, attributes, label):
        def run(est, *args):                      # the numpy path on a copy of the state, then the kernel's
            saved = {a: copy.copy(getattr(est, a)) for a in attributes}
            with cc.switched(False):
                method(est, *args)
            want = {a: copy.copy(getattr(est, a)) for a in attributes}
            for a, v in saved.items():
                setattr(est, a, v)
            method(est, *args)
            for a in attributes:
                got = getattr(est, a)
                if isinstance(got, np.ndarray):
                    floats = got.dtype.kind == 'f'
                    assert got.dtype == want[a].dtype and np.array_equal(got, want[a], equal_nan=floats), a
                else:
                    assert got == want[a], a
            checked[label] += 1
        return run

    for k in range(200):
        s = model.sample()
        if 60 <= k < 63 or 150 <= k < 156:            # gaps in the turn and at rest (< max_gap_s)
            model.step()
            continue
        if k == 90:
            s = dataclasses.replace(s, tilt=s.tilt.copy())
            s.tilt[3, 0] += 1e-2                        # an outlier, far outside the gate
        if k == 120:
            for est in (fast, ref):
                est.P[4, 0, 0] = np.nan                 # run 4 is lost: restarted alone
        monkeypatch.setattr(kt, 'two_position_predict', two_position_checked)
        monkeypatch.setattr(kb, 'predict', predict_checked)
        monkeypatch.setattr(kb, 'update_gated', update_checked)
        monkeypatch.setattr(es.KalmanEstimator, '_publish_estimate',
                            checked_against_numpy(publish, published, 'publish'))
        monkeypatch.setattr(es.KalmanEstimator, '_monitor',
                            checked_against_numpy(monitor, monitored, 'monitor'))
        fast.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
        monkeypatch.undo()
        with cc.switched(False):
            ref.update(s.t, s.tilt, s.velocity, s.gimbal_angle, s.gimbal_rate)
        if fast.wants_index() | ref.wants_index():
            model.command_index()
        model.step()
    assert checked['predict'] > 180 and checked['update'] > 180 and checked['rejected'] >= 1
    assert checked['publish'] > 180 and checked['monitor'] > 180
    assert method == 'kalman' or checked['turning'] == fast.n_turn - 3      # every sample of the turn
    assert ref.restarts == fast.restarts == 1 and '1 of 6 runs' in ref.events[-1]
    assert fast.turns == ref.turns == (method != 'kalman') and fast.phase == ref.phase
    np.testing.assert_allclose(fast.azimuth_sigma, ref.azimuth_sigma, rtol=1e-9)
    np.testing.assert_allclose(fast.platform_azimuth, ref.platform_azimuth, rtol=0, atol=1e-9)
    _close(fast.x, ref.x, 1e-9)
