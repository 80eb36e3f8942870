"""Accuracy study: estimators over random headings *and* random swing phases, beside the limit.

The Monte Carlo tool draws the heading and every run's noise; here each run also gets
its own phase of the vehicle swing (uniform), since the swing's residual on the
platform at the moment of the answer is one of double gyrocompassing's error terms.
The phase is ``PlatformParams.swing_phase_deg``, drawn per run by
:func:`~gyrocompass_ros.analysis.montecarlo.runs.scenario`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...core.estimators import make_estimator
from ...core.params import AlignmentParams, PlatformParams
from ...core.platform import PlatformModel
from ...core.procedure import run_alignment
from ...core.units import DEG
from . import stats
from .runs import scenario


def PhasedPlatform(runs, phase_rad) -> PlatformModel:
    """The platform model with each run's vehicle swing started at its own phase [rad]."""
    return PlatformModel([r.replace(swing_phase_deg=float(np.degrees(ph)))
                          for r, ph in zip(runs, np.asarray(phase_rad, float))])


@dataclass
class Study:
    """One method over all runs: arrays ``(T, N)``."""
    label: str
    t: np.ndarray
    error: np.ndarray
    sigma: np.ndarray
    wall_s: float

    def at(self, t_s: float) -> dict:
        """p95, RMS, sigma RMS [deg] and NEES at the recorded time nearest ``t_s``."""
        k = int(np.argmin(np.abs(self.t - t_s)))
        e, s = self.error[k], self.sigma[k]
        pct = stats.error_percentiles(e)
        ok = np.isfinite(e)
        return {'t': float(self.t[k]), 'p95_deg': float(pct['p95'] / DEG), 'rms_deg': float(pct['rms'] / DEG),
                'sigma_rms_deg': float(np.sqrt(np.mean(s ** 2)) / DEG),
                'nees': float(stats.nees(e[ok], s[ok])) if ok.all() else float('nan'),
                'answered': float(ok.mean())}


def runs_and_phases(base: PlatformParams, n: int, seed: int):
    """``n`` runs with random headings and seeds (as ``montecarlo``) and random swing phases."""
    runs = scenario(base, n, seed)
    return runs, np.radians([r.swing_phase_deg for r in runs])


def run_study(base: PlatformParams, estimators: dict, n: int = 1000, seed: int = 0,
              duration_s: float = 900.0, every: int = 10, block: int = 500) -> dict:
    """Run each ``label -> (AlignmentParams, method)`` over the same ``n`` runs.

    Returns ``label -> Study``.  Methods are run one at a time (each commands its own
    turn), ``block`` runs at a time.
    """
    runs, phases = runs_and_phases(base, n, seed)
    out = {}
    for label, (ap, method) in estimators.items():
        t0 = time.perf_counter()
        errs, sigs, t = [], [], None
        for start in range(0, n, block):
            sl = slice(start, start + block)
            chunk = runs[sl]
            trace, _ = run_alignment(PlatformModel(chunk), make_estimator(ap, len(chunk), method),
                                     duration_s, record_every=every)
            errs.append(trace.error)
            sigs.append(trace.sigma)
            t = trace.t
        out[label] = Study(label, t, np.concatenate(errs, axis=1), np.concatenate(sigs, axis=1),
                           time.perf_counter() - t0)
    return out


def double_study(base: PlatformParams | None = None, n: int = 200, seed: int = 0, modes=('fit',),
                 **alignment) -> dict:
    """Double gyrocompassing (``double_estimate`` per mode) over ``n`` runs; ``mode -> Study``."""
    base = base or PlatformParams()
    ap = AlignmentParams(method='double', **alignment)
    return run_study(base, {m: (ap.replace(double_estimate=m), 'double') for m in modes}, n, seed,
                     duration_s=ap.position1_time_s + 20.0 + ap.position2_time_s, every=20)
