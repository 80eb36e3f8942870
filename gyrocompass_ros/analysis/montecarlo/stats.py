"""Statistics of heading errors over many runs: percentiles, RMS, NEES and its bounds."""
from __future__ import annotations

import numpy as np
from scipy.stats import chi2


def error_percentiles(error: np.ndarray, q=(50.0, 95.0)) -> dict[str, np.ndarray]:
    """Percentiles of ``|error|`` over runs (last axis), plus max and RMS; nan counts as inf.

    A run without an estimate yet (nan) is worse than any number, so it pushes the
    percentiles up rather than being dropped.
    """
    a = np.abs(np.asarray(error, float))
    a = np.where(np.isnan(a), np.inf, a)
    out = {f'p{int(v)}': np.percentile(a, v, axis=-1, method='inverted_cdf') for v in q}
    out['max'] = a.max(axis=-1)
    with np.errstate(invalid='ignore'):
        out['rms'] = np.sqrt(np.mean(a ** 2, axis=-1))
    return out


def nees(error: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared averaged over runs (last axis): mean (e / sigma)^2.

    For a consistent 1-D estimate it is chi-square with N degrees of freedom over N.
    """
    return np.mean((np.asarray(error) / np.asarray(sigma)) ** 2, axis=-1)


def nees_bounds(n_runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds of the run-averaged NEES of a consistent 1-D estimate."""
    lo, hi = chi2.ppf([(1 - confidence) / 2, (1 + confidence) / 2], n_runs)
    return lo / n_runs, hi / n_runs


def time_to_percentile(times: np.ndarray, q: float = 95.0) -> float:
    """The ``q``-th percentile of per-run times (nan = never, counted as inf)."""
    t = np.where(np.isnan(times), np.inf, times)
    return float(np.percentile(t, q, method='inverted_cdf'))
