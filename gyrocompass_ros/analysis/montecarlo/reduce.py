"""Streaming statistics of heading errors: a fixed-size, mergeable reducer per method.

A Monte Carlo study runs in chunks; each chunk's ``(T, N)`` error and sigma arrays are
reduced at once to a :class:`ErrorStats` whose size depends on the number of recorded
times ``T`` and never on the number of runs, and reducers merge exactly:

* counts (runs, finite estimates, runs within 3 sigma), a histogram of ``|error|`` per
  time and a histogram of each run's time to the bound are integers, so merging is
  exact and order-free;
* ``max |error|`` is exact;
* sums of ``error^2``, ``sigma^2`` and ``(error / sigma)^2`` are float64 sums; merged in
  chunk order (what :mod:`.study` does) they are reproducible bit for bit, and they
  equal the all-in-memory sums to rounding (1e-15 relative).

Percentiles come from the ``|error|`` histogram: ``BINS_PER_DECADE`` = 100 log-spaced
bins from ``1e-5`` to ``1e3`` deg, so a percentile is known to a factor
``10**(1/100)`` (2.3%); it is reported at the bin's geometric centre (within 1.2% of
the exact inverted-CDF percentile) and never above the exact maximum.  A run without
an estimate yet (nan) counts as worse than any number, as in :mod:`.stats`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np

from . import stats

DEG = np.pi / 180.0
BINS_PER_DECADE = 100
LOG_MIN, LOG_MAX = -5, 3                    # |error| histogram range, log10 deg
N_BINS = (LOG_MAX - LOG_MIN) * BINS_PER_DECADE
# bin 0: below 1e-5 deg (including 0); bins 1..N_BINS: the log bins; last: >= 1e3 or nan
EDGES_DEG = np.logspace(LOG_MIN, LOG_MAX, N_BINS + 1)


def _bin_index(abs_error_deg: np.ndarray) -> np.ndarray:
    """Histogram bin of each ``|error|`` [deg] (nan and inf go to the last bin)."""
    a = np.where(np.isfinite(abs_error_deg), abs_error_deg, np.inf)
    return np.searchsorted(EDGES_DEG, a, side='right')


@dataclass
class ErrorStats:
    """Sufficient statistics of one method's heading error over runs, per recorded time.

    Arrays have a leading time axis of length ``T`` (the recorded times ``t``); the
    time-to-bound histogram has ``T + 1`` bins, the last one for "never".
    """
    t: np.ndarray                  # (T,) recorded times [s]
    bound: float                   # bound of the time-to-bound statistic [rad]
    n: int                         # runs
    hist: np.ndarray               # (T, N_BINS + 2) int64 counts of |error|
    n_finite: np.ndarray           # (T,) runs with an estimate (finite error and sigma)
    sum_e2: np.ndarray             # (T,) sum of error^2 over finite runs [rad^2]
    sum_s2: np.ndarray             # (T,) sum of sigma^2 over finite runs [rad^2]
    sum_z2: np.ndarray             # (T,) sum of (error / sigma)^2 over finite runs
    n_3sigma: np.ndarray           # (T,) runs with |error| <= 3 sigma
    max_abs: np.ndarray            # (T,) max |error| (inf once a run has no estimate) [rad]
    ttb_hist: np.ndarray           # (T + 1,) per-run index of the time to the bound

    # ------------------------------------------------------------------ build / merge
    @classmethod
    def empty(cls, t: np.ndarray, bound: float) -> 'ErrorStats':
        T = len(t)
        return cls(t=np.asarray(t, float), bound=float(bound), n=0,
                   hist=np.zeros((T, N_BINS + 2), np.int64), n_finite=np.zeros(T, np.int64),
                   sum_e2=np.zeros(T), sum_s2=np.zeros(T), sum_z2=np.zeros(T),
                   n_3sigma=np.zeros(T, np.int64), max_abs=np.zeros(T), ttb_hist=np.zeros(T + 1, np.int64))

    @classmethod
    def from_runs(cls, t: np.ndarray, error: np.ndarray, sigma: np.ndarray, bound: float) -> 'ErrorStats':
        """Reduce ``(T, N)`` errors and sigmas [rad] of ``N`` runs."""
        error = np.asarray(error, float)
        sigma = np.asarray(sigma, float)
        T, N = error.shape
        s = cls.empty(t, bound)
        s.n = N
        a = np.abs(error)
        idx = _bin_index(a / DEG)
        rows = np.repeat(np.arange(T), N)
        np.add.at(s.hist, (rows, idx.ravel()), 1)
        fin = np.isfinite(error) & np.isfinite(sigma)
        e = np.where(fin, error, 0.0)
        sg = np.where(fin, sigma, 1.0)
        s.n_finite = fin.sum(axis=1)
        s.sum_e2 = np.sum(e * e, axis=1)
        s.sum_s2 = np.sum(np.where(fin, sg * sg, 0.0), axis=1)
        s.sum_z2 = np.sum(np.where(fin, (e / sg) ** 2, 0.0), axis=1)
        s.n_3sigma = np.sum(fin & (np.abs(e) <= 3.0 * sg), axis=1)
        s.max_abs = np.where(np.isnan(a), np.inf, a).max(axis=1) if N else np.zeros(T)
        s.ttb_hist = np.bincount(time_to_index(a, bound), minlength=T + 1)
        return s

    def merge(self, other: 'ErrorStats') -> 'ErrorStats':
        """Add ``other``'s runs (same recorded times and bound) to this one, in place."""
        if self.t.shape != other.t.shape or not np.array_equal(self.t, other.t) or self.bound != other.bound:
            raise ValueError('cannot merge statistics over different recorded times or bounds')
        self.n += other.n
        for name in ('hist', 'n_finite', 'sum_e2', 'sum_s2', 'sum_z2', 'n_3sigma', 'ttb_hist'):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.max_abs = np.maximum(self.max_abs, other.max_abs)
        return self

    # ------------------------------------------------------------------ storage
    def to_arrays(self, prefix: str = '') -> dict[str, np.ndarray]:
        return {prefix + f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays, prefix: str = '') -> 'ErrorStats':
        kw = {f.name: np.asarray(arrays[prefix + f.name]) for f in fields(cls)}
        kw['n'] = int(kw['n'])
        kw['bound'] = float(kw['bound'])
        return cls(**kw)

    @property
    def nbytes(self) -> int:
        """Size of the state: independent of the number of runs reduced."""
        return sum(np.asarray(getattr(self, f.name)).nbytes for f in fields(self))

    # ------------------------------------------------------------------ figures
    def percentile(self, q: float) -> np.ndarray:
        """``q``-th percentile of ``|error|`` per time [rad] (inverted CDF, from the histogram)."""
        need = np.ceil(q / 100.0 * self.n - 1e-9).astype(np.int64).clip(1, None)
        k = np.argmax(np.cumsum(self.hist, axis=1) >= need, axis=1)
        lo = np.concatenate([[0.0], EDGES_DEG])[k]
        hi = np.concatenate([EDGES_DEG, [np.inf]])[k]
        centre = np.where(k == 0, hi, np.where(np.isinf(hi), np.inf, np.sqrt(lo * hi)))
        return np.minimum(centre * DEG, self.max_abs)

    def rms(self) -> np.ndarray:
        """RMS error per time [rad]; inf while some run has no estimate."""
        with np.errstate(invalid='ignore', divide='ignore'):
            return np.where(self.n_finite == self.n, np.sqrt(self.sum_e2 / np.maximum(self.n, 1)), np.inf)

    def sigma_rms(self) -> np.ndarray:
        """RMS of the estimators' sigma per time [rad]; nan while some run has no estimate."""
        return np.where(self.n_finite == self.n, np.sqrt(self.sum_s2 / max(self.n, 1)), np.nan)

    def nees(self) -> np.ndarray:
        """Run-averaged NEES per time; nan while some run has no estimate."""
        return np.where(self.n_finite == self.n, self.sum_z2 / max(self.n, 1), np.nan)

    def within_3sigma(self) -> np.ndarray:
        """Share of runs with ``|error| <= 3 sigma`` per time (no estimate counts as outside)."""
        return self.n_3sigma / max(self.n, 1)

    def time_to_bound_percentile(self, q: float) -> float:
        """``q``-th percentile over runs of the time after which ``|error|`` stays within the bound."""
        need = max(1, int(np.ceil(q / 100.0 * self.n - 1e-9)))
        k = int(np.argmax(np.cumsum(self.ttb_hist) >= need))
        return float(self.t[k]) if k < self.t.size else float('inf')

    def nees_bounds(self) -> tuple[float, float]:
        return stats.nees_bounds(max(self.n, 1))


def time_to_index(abs_error: np.ndarray, bound: float) -> np.ndarray:
    """Per run (columns), the first time index after which ``|error| <= bound`` to the end.

    ``T`` (one past the last index) means never; nan counts as outside the bound.
    """
    bad = ~(abs_error <= bound)
    T = bad.shape[0]
    last_bad = np.where(bad.any(axis=0), T - 1 - np.argmax(bad[::-1], axis=0), -1)
    return last_bad + 1


def chunk_arrays(task: dict, traces, heading_deg, swing_phase_deg, t0: float, c0: float) -> dict:
    """What a study stores of one chunk: each method's streamed statistics, final error and
    sigma, time to the bound per run, the runs' headings and swing phases, and the chunk's
    CPU and wall time since ``c0`` (``process_time``) and ``t0`` (``perf_counter``)."""
    bound = task['bound_deg'] * DEG
    out = {'heading_deg': np.asarray(heading_deg, float),
           'swing_phase_deg': np.asarray(swing_phase_deg, float)}
    for m, tr in zip(task['methods'], traces):
        out.update(ErrorStats.from_runs(tr.t, tr.error, tr.sigma, bound).to_arrays(f'{m}/'))
        out[f'{m}/final_error'] = tr.error[-1].copy()
        out[f'{m}/final_sigma'] = tr.sigma[-1].copy()
        k = time_to_index(np.abs(tr.error), bound)
        out[f'{m}/time_to_bound'] = np.where(k < tr.t.size, tr.t[np.minimum(k, tr.t.size - 1)], np.nan)
    out['cpu_s'] = np.array(time.process_time() - c0)
    out['wall_s'] = np.array(time.perf_counter() - t0)
    return out
