"""The runs of a Monte Carlo study: each run's seed, and the draws made from it.

Run ``i`` of a study seeded ``seed`` has the seed :func:`run_seed` ``(seed, i)`` whatever the
run count, chunking or grid point (common random numbers); the platform's runs
(:func:`scenario`) and the strapdown IMU's (:func:`strapdown_scenario`) draw their vehicle
heading (and the platform's swing phase and systematic errors) from the fourth child of that
seed's ``SeedSequence`` (the models draw from the first three).  :mod:`.study` and
:mod:`.strapdown_study` both build their chunks from here.
"""
from __future__ import annotations

import numpy as np

from ...core.params import AlignmentParams, PlatformParams
from ...core.strapdown.params import StrapdownParams


def run_seed(seed: int, i: int) -> int:
    """Seed of run ``i`` of a study seeded ``seed`` (independent of the run count and chunking)."""
    return int(np.random.SeedSequence([seed, i]).generate_state(1)[0] >> 1)


def scenario(base: PlatformParams, n: int, seed: int, priors: AlignmentParams | None = None,
             start: int = 0) -> list[PlatformParams]:
    """Runs ``start .. start + n - 1`` of ``base``, each with its own seed and draws.

    From the run's seed (the fourth child of its ``SeedSequence``; the platform model uses
    the first three): the vehicle heading uniform in [0, 360) deg, the phase of the vehicle
    swing uniform in [0, 360) deg (a common phase would bias every run the same way), and
    with ``priors`` the systematic errors (x/y drifts, azimuth drift, accelerometer bias)
    from the estimators' own priors instead of the scenario's fixed values, the population
    a filter's sigma speaks about.
    """
    runs = []
    for i in range(start, start + n):
        s = run_seed(seed, i)
        g = np.random.default_rng(np.random.SeedSequence(s, spawn_key=(3,)))
        heading, phase = g.uniform(0.0, 360.0, 2)
        kw = dict(vehicle_heading_deg=float(heading), swing_phase_deg=float(phase), seed=s)
        if priors is not None:
            d = g.standard_normal(4)
            kw.update(drift_x_deg_h=float(d[0] * priors.drift_prior_deg_h),
                      drift_y_deg_h=float(d[1] * priors.drift_prior_deg_h),
                      drift_z_deg_h=float(d[2] * priors.azimuth_drift_deg_h),
                      accel_bias_g=float(d[3] * priors.accel_bias_prior_g))
        runs.append(base.replace(**kw))
    return runs


def strapdown_scenario(base: StrapdownParams, n: int, seed: int, start: int = 0) -> list[StrapdownParams]:
    """Runs ``start .. start + n - 1``: each its own seed (:func:`run_seed`) and a heading
    uniform in [0, 360) deg from it (the fourth child of its ``SeedSequence``, as the platform's)."""
    runs = []
    for i in range(start, start + n):
        s = run_seed(seed, i)
        g = np.random.default_rng(np.random.SeedSequence(s, spawn_key=(3,)))
        runs.append(base.replace(vehicle_heading_deg=float(g.uniform(0.0, 360.0)), seed=s))
    return runs
