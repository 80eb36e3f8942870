"""Monte Carlo: statistics checked on known distributions, chunked = in memory, resume,
engines, the per-run swing phase, results reproducible by seed."""
import json

import numpy as np
import pytest

from gyrocompass_ros.analysis.cli import montecarlo
from gyrocompass_ros.analysis.montecarlo import stats, study
from gyrocompass_ros.analysis.montecarlo.engines import DaskEngine, LocalEngine
from gyrocompass_ros.analysis.montecarlo.reduce import ErrorStats
from gyrocompass_ros.analysis.montecarlo.runs import scenario
from gyrocompass_ros.analysis.montecarlo.study import StudyError, StudySpec, run_study
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import run_alignment
from gyrocompass_ros.core.units import DEG

SHORT = {'position1_time_s': 40.0, 'position2_time_s': 40.0, 'window_s': 10.0}
OUTPUTS = ('summary.json', 'table.csv', 'timeseries.csv', 'runs.csv', 'study.json')


def test_percentiles_and_rms_of_a_known_distribution():
    rng = np.random.default_rng(0)
    e = rng.standard_normal(200_000)
    s = stats.error_percentiles(e)
    assert s['p50'] == pytest.approx(0.6745, abs=0.01)       # median of |N(0,1)|
    assert s['p95'] == pytest.approx(1.9600, abs=0.02)
    assert s['rms'] == pytest.approx(1.0, abs=0.01)


def test_nan_counts_as_worse_than_any_error():
    e = np.array([0.1, 0.2, np.nan, np.nan])
    assert np.isinf(stats.error_percentiles(e)['p95'])
    assert stats.time_to_percentile(np.array([1.0, np.nan]), 50.0) == 1.0
    assert np.isinf(stats.time_to_percentile(np.array([1.0, np.nan]), 95.0))


def test_nees_of_a_consistent_estimate_is_inside_its_bounds():
    rng = np.random.default_rng(1)
    n = 1000
    sigma = rng.uniform(0.5, 2.0, n)
    lo, hi = stats.nees_bounds(n)
    inside = [lo <= stats.nees(sigma * rng.standard_normal(n), sigma) <= hi for _ in range(200)]
    assert 0.90 <= np.mean(inside) <= 0.99                   # 95% two-sided
    assert stats.nees(2 * sigma * rng.standard_normal(n), sigma) > hi   # overconfident by 2x


def _fake_traces(seed, T=30, N=1000):
    rng = np.random.default_rng(seed)
    t = np.arange(T) * 5.0
    sigma = (0.5 + rng.uniform(0, 1, (T, N))) * np.linspace(1, 0.01, T)[:, None] * DEG
    error = sigma * rng.standard_normal((T, N))
    error[:3, :400] = np.nan                                  # no estimate yet in some runs
    return t, error, sigma


@pytest.mark.reproducibility
def test_chunked_statistics_equal_the_all_in_memory_statistics():
    t, error, sigma = _fake_traces(2)
    bound = 0.1 * DEG
    whole = ErrorStats.from_runs(t, error, sigma, bound)
    merged = ErrorStats.empty(t, bound)
    for a in range(0, error.shape[1], 137):                   # uneven chunks
        merged.merge(ErrorStats.from_runs(t, error[:, a:a + 137], sigma[:, a:a + 137], bound))
    for name in ('n', 'hist', 'n_finite', 'n_3sigma', 'max_abs', 'ttb_hist'):
        assert np.array_equal(getattr(merged, name), getattr(whole, name)), name
    for name in ('sum_e2', 'sum_s2', 'sum_z2'):
        np.testing.assert_allclose(getattr(merged, name), getattr(whole, name), rtol=1e-12)
    # and the figures agree with the exact ones of stats (percentiles to the histogram's 1.2%)
    exact = stats.error_percentiles(error)
    k = slice(3, None)
    np.testing.assert_allclose(merged.percentile(95.0)[k], exact['p95'][k], rtol=0.012)
    np.testing.assert_allclose(merged.percentile(50.0)[k], exact['p50'][k], rtol=0.012)
    assert np.isinf(merged.percentile(95.0)[0]) and np.isinf(exact['p95'][0])    # 40% without an estimate
    assert merged.percentile(50.0)[0] == pytest.approx(exact['p50'][0], rel=0.012)
    np.testing.assert_allclose(merged.rms()[k], exact['rms'][k], rtol=1e-12)
    np.testing.assert_allclose(merged.nees()[k], stats.nees(error[k], sigma[k]), rtol=1e-12)
    np.testing.assert_allclose(merged.within_3sigma()[k], np.mean(np.abs(error[k]) <= 3 * sigma[k], axis=1))
    # time to the bound: the same per-run times as the in-memory trace's
    from gyrocompass_ros.core.procedure import Trace
    per_run = Trace('x', t, error, sigma, error, None, None).time_to(bound)
    for q in (50.0, 95.0):
        assert merged.time_to_bound_percentile(q) == stats.time_to_percentile(per_run, q)


def test_reducer_state_size_does_not_grow_with_the_run_count():
    t, error, sigma = _fake_traces(3, N=2000)
    small = ErrorStats.from_runs(t, error[:, :10], sigma[:, :10], 0.1 * DEG)
    big = ErrorStats.from_runs(t, error, sigma, 0.1 * DEG)
    assert small.nbytes == big.nbytes
    merged = ErrorStats.empty(t, 0.1 * DEG)
    for _ in range(50):
        merged.merge(big)
    assert merged.n == 100_000 and merged.nbytes == small.nbytes


@pytest.mark.reproducibility
def test_study_in_chunks_equals_one_batch_on_the_same_seeds(tmp_path):
    spec = dict(runs=12, methods=('kalman_two_position', 'double', 'kalman'), duration_s=120.0, seed=4,
                every=20, params=SHORT)
    one = run_study(StudySpec(chunk=12, **spec), tmp_path / 'one', LocalEngine(1), progress=False,
                    plots=False)
    parts = run_study(StudySpec(chunk=5, **spec), tmp_path / 'parts', LocalEngine(1), progress=False,
                      plots=False)
    # the same runs (seeds from the run index alone), so the same per-run results ...
    assert (tmp_path / 'one' / 'runs.csv').read_text() == (tmp_path / 'parts' / 'runs.csv').read_text()
    # ... and the same statistics (counts exact, sums to rounding)
    for m, a in one['methods'].items():
        b = parts['methods'][m]
        assert a['time_to_0.1deg_p95_s'] == b['time_to_0.1deg_p95_s']
        for t, x in a['at'].items():
            for key, v in x.items():
                w = b['at'][t][key]
                assert (v == w if v is None or isinstance(v, bool)
                        else v == pytest.approx(w, rel=1e-12)), (m, t, key)


def _outputs(path):
    return {name: (path / name).read_bytes() for name in OUTPUTS}


@pytest.mark.reproducibility
def test_resumed_study_equals_an_uninterrupted_one(tmp_path):
    spec = StudySpec(runs=9, methods=('kalman_two_position', 'single'), duration_s=90.0, seed=8, chunk=3,
                     every=30, params=SHORT)
    run_study(spec, tmp_path / 'full', LocalEngine(1), progress=False, plots=False)
    part = run_study(spec, tmp_path / 'resumed', LocalEngine(1), progress=False, plots=False, stop_after=2)
    assert part == {'complete': False, 'chunks_done': 2, 'chunks': 6}
    assert len(list((tmp_path / 'resumed' / 'chunks').glob('*.npz'))) == 2
    again = run_study(spec, tmp_path / 'resumed', LocalEngine(1), progress=False, plots=False)
    assert again['timing']['chunks_resumed'] == 2 and again['timing']['chunks_run'] == 4
    assert _outputs(tmp_path / 'full') == _outputs(tmp_path / 'resumed')
    # a different study in the same directory is refused, not mixed in
    with pytest.raises(StudyError, match=r'different study \(seed differ'):
        run_study(StudySpec(**{**spec.__dict__, 'seed': 9}), tmp_path / 'resumed', LocalEngine(1),
                  progress=False)


@pytest.mark.reproducibility
def test_every_engine_gives_the_same_result(tmp_path):
    spec = StudySpec(runs=8, methods=('kalman_two_position', 'kalman'), duration_s=60.0, seed=2, chunk=4,
                     every=20, params=SHORT)
    run_study(spec, tmp_path / 'serial', LocalEngine(1), progress=False, plots=False)
    run_study(spec, tmp_path / 'pool', LocalEngine(2), progress=False, plots=False)
    cluster = run_study(spec, tmp_path / 'dask', DaskEngine('local:2'), progress=False, plots=False)
    assert cluster['timing']['engine'] == 'dask local:2'
    assert _outputs(tmp_path / 'serial') == _outputs(tmp_path / 'pool') == _outputs(tmp_path / 'dask')


@pytest.mark.reproducibility
def test_study_is_reproducible_with_a_seed(tmp_path):
    args = dict(n=6, methods=['kalman_two_position', 'double'], duration_s=120.0, block=4, every=20,
                params=SHORT)
    a = study.run(seed=5, out=tmp_path / 'a', plots=False, **args)
    b = study.run(seed=5, out=tmp_path / 'b', plots=False, **args)
    c = study.run(seed=6, out=None, **args)
    assert _outputs(tmp_path / 'a') == _outputs(tmp_path / 'b')
    for s in (a, b, c):
        s.pop('timing')
    assert json.dumps(a) == json.dumps(b)
    assert json.dumps(a['methods']) != json.dumps(c['methods'])
    runs = (tmp_path / 'a' / 'runs.csv').read_text().splitlines()
    assert len(runs) == 1 + 2 * 6


def test_cli_writes_plots_and_refuses_bad_methods(tmp_path, capsys):
    out = tmp_path / 'mc'
    assert montecarlo.main(['-n', '4', '--duration', '90', '--methods', 'kalman_two_position',
                            '--out', str(out), '--no-progress', '--workers', '1']) == 0
    assert (out / 'error_vs_time.png').stat().st_size > 10_000
    assert (out / 'error_vs_heading.png').stat().st_size > 10_000
    assert 'kalman_two_position' in capsys.readouterr().out
    assert montecarlo.main(['--methods', 'magic', '--out', str(tmp_path / 'm')]) == 1
    err = capsys.readouterr().err
    assert 'magic' in err and err.count('\n') == 1
    assert montecarlo.main(['-n', '2', '--scheduler', 'nowhere', '--out', str(tmp_path / 'm')]) == 1
    assert 'tcp://HOST:PORT' in capsys.readouterr().err


def test_biases_drawn_from_the_priors():
    priors = AlignmentParams()
    runs = scenario(PlatformParams(), 2000, 3, priors)
    dx = np.array([r.drift_x_deg_h for r in runs])
    ba = np.array([r.accel_bias_g for r in runs])
    assert np.std(dx) == pytest.approx(priors.drift_prior_deg_h, rel=0.05)
    assert np.std(ba) == pytest.approx(priors.accel_bias_prior_g, rel=0.05)
    fixed = scenario(PlatformParams(), 5, 3)
    assert {r.drift_x_deg_h for r in fixed} == {3.0}


def test_swing_phase_is_drawn_per_run_from_the_runs_seed():
    runs = scenario(PlatformParams(), 2000, 11)
    phase = np.array([r.swing_phase_deg for r in runs])
    assert len(set(phase)) == phase.size
    assert 0.0 <= phase.min() and phase.max() < 360.0
    assert np.histogram(phase, bins=8, range=(0, 360))[0].min() > 200          # uniform: 250 per bin
    # a run's draws depend on its index and the study seed only, not on the chunk it is in
    chunk = scenario(PlatformParams(), 3, 11, start=1000)
    assert [r.swing_phase_deg for r in chunk] == list(phase[1000:1003])
    assert [r.seed for r in chunk] == [r.seed for r in runs[1000:1003]]


def test_mean_error_is_not_biased_by_a_common_swing_phase():
    """A slow, large swing (5 deg / 60 s): with the phase drawn per run (every run its
    own) the mean error over runs is zero within its standard error."""
    base = PlatformParams(swing_amplitude_deg=5.0, swing_period_s=60.0)
    n = 64
    drawn = scenario(base, n, 1)
    common = [r.replace(swing_phase_deg=0.0) for r in drawn]
    z = {}
    for name, runs in (('common', common), ('drawn', drawn)):
        tr, _ = run_alignment(PlatformModel(runs),
                              make_estimator(AlignmentParams(), n, 'kalman_two_position'),
                              200.0, record_every=40)
        late = tr.t >= 140.0
        e = tr.error[late]
        z[name] = np.abs(e.mean(axis=1)) / (e.std(axis=1) / np.sqrt(n))      # |mean| in standard errors
    # the two-position filter now follows the swing it sees in the gimbal reading, so
    # even a common phase biases it little; drawn per run, the mean is zero within 3.5 SE
    assert len({round(r.swing_phase_deg, 6) for r in drawn}) == n
    assert np.all(z['drawn'] < 3.5)


def test_swing_phase_shifts_the_vehicle_swing_and_the_platform_residual_alike():
    """Phase phi at t = 0 is the phase-0 swing advanced by phi / omega, for both terms."""
    p0 = PlatformParams(swing_amplitude_deg=2.0, swing_period_s=8.0)
    shifted = PlatformModel(p0.replace(swing_phase_deg=90.0))
    plain = PlatformModel(p0)
    t = np.linspace(0.0, 20.0, 41)
    for ti in t:
        a = shifted._swing(ti)
        b = plain._swing(ti + 2.0)                                # 90 deg of an 8 s period
        np.testing.assert_allclose(np.ravel(a), np.ravel(b), rtol=0, atol=1e-12)
    s = shifted.sample()
    assert s.vehicle_heading[0] == pytest.approx(p0.vehicle_heading_deg * DEG + 2.0 * DEG, abs=1e-12)
    assert PlatformModel(p0).sample().vehicle_heading[0] == pytest.approx(p0.vehicle_heading_deg * DEG)
