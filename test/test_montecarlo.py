"""Monte Carlo: statistics checked on known distributions, results reproducible by seed."""
import json

import numpy as np
import pytest

from gyrocompass_ros.analysis import montecarlo, stats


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


def test_study_is_reproducible_with_a_seed(tmp_path):
    args = dict(n=6, methods=['kalman_two_position', 'double'], duration_s=120.0, block=4, every=20,
                params={'position1_time_s': 40.0, 'position2_time_s': 40.0, 'window_s': 10.0},
                progress=lambda *a: None)
    a = montecarlo.run(seed=5, out=tmp_path / 'a', plots=False, **args)
    b = montecarlo.run(seed=5, out=tmp_path / 'b', plots=False, **args)
    c = montecarlo.run(seed=6, out=None, **args)
    assert (tmp_path / 'a' / 'timeseries.csv').read_text() == (tmp_path / 'b' / 'timeseries.csv').read_text()
    for s in (a, b, c):
        for m in s['methods'].values():
            m.pop('wall_s')
    assert json.dumps(a) == json.dumps(b)
    assert json.dumps(a['methods']) != json.dumps(c['methods'])
    runs = (tmp_path / 'a' / 'runs.csv').read_text().splitlines()
    assert len(runs) == 1 + 2 * 6


def test_cli_writes_plots_and_refuses_bad_methods(tmp_path, capsys):
    out = tmp_path / 'mc'
    assert montecarlo.main(['-n', '4', '--duration', '90', '--methods', 'kalman_two_position',
                            '--out', str(out)]) == 0
    assert (out / 'error_vs_time.png').stat().st_size > 10_000
    assert (out / 'error_vs_heading.png').stat().st_size > 10_000
    assert 'kalman_two_position' in capsys.readouterr().out
    assert montecarlo.main(['--methods', 'magic']) == 2
    assert 'magic' in capsys.readouterr().err


def test_biases_drawn_from_the_priors():
    from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
    priors = AlignmentParams()
    runs = montecarlo.scenario(PlatformParams(), 2000, 3, priors)
    dx = np.array([r.drift_x_deg_h for r in runs])
    ba = np.array([r.accel_bias_g for r in runs])
    assert np.std(dx) == pytest.approx(priors.drift_prior_deg_h, rel=0.05)
    assert np.std(ba) == pytest.approx(priors.accel_bias_prior_g, rel=0.05)
    fixed = montecarlo.scenario(PlatformParams(), 5, 3)
    assert {r.drift_x_deg_h for r in fixed} == {3.0}
