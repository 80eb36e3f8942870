"""Side by side with pyins (python-ins 1.0.1) on identical IMU streams, per grade (RESULTS.md).

    python bench/bench_strapdown_peer.py                 # 200 runs per grade, 15 min (hours on 2 cores)
    python bench/bench_strapdown_peer.py -n 20 --duration 300 --grades navigation

Each run's stream is pyins' own: ``pyins.sim.generate_imu`` of a parked, level IMU (heading
from the run's seed among ten, one 180 deg rotation about the vertical at 60 s with the model's
profile, 100 Hz increments) and ``pyins.inertial_sensor.Parameters`` errors (bias, white noise,
scale factor and misalignment from the grade; pyins has no Gauss-Markov bias, so the bias
instability is 0 for both).  Both filters get the same increments:

* ours: ``strapdown_kalman`` (coarse alignment in the first 60 s, then the fine filter), told the
  grade (bias instability 0);
* pyins: ``pyins.filters.run_feedback_filter`` from t = 0 with zero NED-velocity measurements
  (``measurements.NedVelocity``, sd = our zero-velocity sigma) every 10 s, ``time_step`` 10 s (its
  per-step pandas work, ~60 ms, makes 1 s steps cost a minute per run: 10 hours here), its
  ``EstimationModel`` told the same biases and noise, started from the truth perturbed by our
  coarse alignment's sigma (heading: the grade's coarse sigma at 60 s; level: accelerometer bias /
  g): the attitude our coarse alignment gives at 60 s, handed to it at t = 0.

Printed per grade and time: RMS heading error, RMS sigma and NEES (mean of (error/sigma)^2, with
the 95% chi-square bounds for the run count) of each; prints figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import chi2

# pyins 1.0.1 predates pandas 3: with its pyarrow-backed string columns pyins' per-step DataFrame
# handling takes twice as long; the object strings it was written for are kept
pd.set_option('future.infer_string', False)

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gyrocompass_ros.core.schema import load_yaml  # noqa: E402
from gyrocompass_ros.core.strapdown.estimators import make_strapdown  # noqa: E402
from gyrocompass_ros.core.strapdown.imu import ImuBlock  # noqa: E402
from gyrocompass_ros.core.strapdown.limit import rotation_angle  # noqa: E402
from gyrocompass_ros.core.strapdown.params import StrapdownAlignmentParams, StrapdownParams, sensor_si  # noqa: E402
from gyrocompass_ros.core.units import DEG  # noqa: E402

GRADES = ('navigation', 'tactical', 'mems')
TIMES = (300.0, 900.0)
LAT, LON, ALT = 45.0, 10.0, 0.0
HEADINGS = np.arange(10) * 36.0 + 7.0
PYINS_STEP_S = 10.0          # pyins' filter step and zero-velocity rate (its pandas loop: ~60 ms a step)


def params(grade: str):
    vals = dict(load_yaml(REPO / 'config' / f'strapdown_{grade}.yaml'), gyro_bias_instability_deg_h=0.0,
                imu_output='increment')
    return (StrapdownParams.from_mapping(vals, unknown='ignore'),
            StrapdownAlignmentParams.from_mapping(vals, unknown='ignore'))


def clean_stream(p: StrapdownParams, heading_deg: float, duration: float):
    import pyins.sim
    h = 1.0 / p.sample_rate_hz
    t = np.arange(int(round(duration / h)) + 1) * h
    turn = rotation_angle(t, (p.rotation_time_s,), p.rotation_angle_deg * DEG, p.rotation_duration_s)
    yaw = heading_deg + turn / DEG
    rph = np.column_stack([np.zeros_like(t), np.zeros_like(t), yaw])
    traj, imu = pyins.sim.generate_imu(t, np.tile([LAT, LON, ALT], (t.size, 1)), rph, np.zeros((t.size, 3)),
                                       'increment')
    return traj, imu


def one_run(args):
    grade, i, duration, seed = args
    import pyins.filters
    import pyins.inertial_sensor as ins
    import pyins.measurements
    p, ap = params(grade)
    s = sensor_si(p)
    heading = float(HEADINGS[i % HEADINGS.size])
    traj, imu = clean_stream(p, heading, duration)
    rng = np.random.RandomState(seed * 100003 + i)
    gyro_model = ins.EstimationModel(bias_sd=s['gyro_bias'], noise=s['arw'],
                                     scale_misal_sd=None)
    accel_model = ins.EstimationModel(bias_sd=s['accel_bias'], noise=s['vrw'])
    T = np.eye(3) + np.diag(rng.randn(3) * s['scale_factor'])
    off = ~np.eye(3, dtype=bool)
    T[off] += rng.randn(6) * s['misalignment']
    gp = ins.Parameters(transform=T, bias=rng.randn(3) * s['gyro_bias'], noise=s['arw'], rng=rng)
    apar = ins.Parameters(bias=rng.randn(3) * s['accel_bias'], noise=s['vrw'], rng=rng)
    meas = ins.apply_imu_parameters(imu, 'increment', gp, apar)
    truth = np.radians(traj['heading'].values)
    t = imu.index.values
    # ours, on the same increments (the first one, which pyins repeats, only starts the clock)
    est = make_strapdown(ap, 1, 'strapdown_kalman')
    g, f = meas[['gyro_x', 'gyro_y', 'gyro_z']].values, meas[['accel_x', 'accel_y', 'accel_z']].values
    n = int(round(ap.filter_step_s * p.sample_rate_hz))
    ours = {}
    est.update_sample(ImuBlock(t[:1], g[None, :1], f[None, :1], increments=True))
    for k in range(1, t.size, n):
        est.update_sample(ImuBlock(t[k:k + n], g[None, k:k + n], f[None, k:k + n], increments=True))
        for T_ in TIMES:
            if T_ not in ours and t[min(k + n, t.size) - 1] >= T_ - 1e-9:
                kk = min(k + n, t.size) - 1
                ours[T_] = (float(np.angle(np.exp(1j * (est.platform_azimuth[0] - truth[kk])))),
                            float(est.azimuth_sigma[0]))
    # pyins, from a coarse-alignment-like start at t = 0
    coarse_sigma = coarse_sigma_deg(grade)
    level = s['accel_bias'] / 9.81 / DEG
    pva0 = traj.iloc[0].copy()
    pva0['roll'] += rng.randn() * level
    pva0['pitch'] += rng.randn() * level
    pva0['heading'] += rng.randn() * coarse_sigma
    increments = pyins.strapdown.compute_increments_from_imu(meas, 'increment')
    mt = np.arange(PYINS_STEP_S, duration + 1e-9, PYINS_STEP_S)
    zero = pd.DataFrame(np.zeros((mt.size, 3)), index=mt, columns=['VN', 'VE', 'VD'])
    res = pyins.filters.run_feedback_filter(pva0, 1.0, 0.01, max(level, 1e-4), coarse_sigma, increments,
                                            gyro_model, accel_model,
                                            [pyins.measurements.NedVelocity(zero,
                                                                            ap.zero_velocity_sigma_m_s)],
                                            time_step=PYINS_STEP_S)
    theirs = {}
    for T_ in TIMES:
        k = int(np.argmin(np.abs(res.trajectory.index.values - T_)))
        kt = int(np.argmin(np.abs(t - res.trajectory.index.values[k])))
        err = np.radians(res.trajectory['heading'].values[k]) - truth[kt]
        ks = int(np.argmin(np.abs(res.trajectory_sd.index.values - T_)))
        theirs[T_] = (float(np.angle(np.exp(1j * err))),
                      float(np.radians(res.trajectory_sd['heading'].values[ks])))
    return grade, ours, theirs


_COARSE = {}


def coarse_sigma_deg(grade: str) -> float:
    """The coarse alignment's heading sigma at 60 s for the grade (a noiseless run of ours)."""
    if grade not in _COARSE:
        from gyrocompass_ros.core.strapdown.model import StrapdownModel
        from gyrocompass_ros.core.strapdown.procedure import run_strapdown
        p, ap = params(grade)
        p = p.replace(imu_output='rate', sway_roll_deg=0.0, sway_pitch_deg=0.0, sway_yaw_deg=0.0,
                      gust_sigma_deg=0.0)
        tr, _ = run_strapdown([p], ap, ('strapdown_coarse',), 59.0, model=StrapdownModel([p], errors=False))
        _COARSE[grade] = float(min(tr[0].sigma[-1, 0] / DEG, 60.0))
    return _COARSE[grade]


def table(rows) -> str:
    lines = ['| grade | t | runs | ours: RMS error | ours: RMS sigma | ours: NEES | pyins: RMS error | '
             'pyins: RMS sigma | pyins: NEES | NEES 95% bounds |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for grade, res in rows.items():
        n = len(res)
        lo, hi = chi2.ppf(0.025, n) / n, chi2.ppf(0.975, n) / n
        for T_ in TIMES:
            cells = []
            for who in (1, 2):
                e = np.array([r[who][T_][0] for r in res])
                s = np.array([r[who][T_][1] for r in res])
                cells += [f'{np.sqrt(np.mean(e ** 2)) / DEG:.4g}°', f'{np.sqrt(np.mean(s ** 2)) / DEG:.4g}°',
                          f'{np.mean((e / s) ** 2):.3g}']
            lines.append(f'| {grade} | {T_ / 60:g} min | {n} | ' + ' | '.join(cells)
                         + f' | [{lo:.2f}, {hi:.2f}] |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('-n', '--runs', type=int, default=200)
    ap.add_argument('--duration', type=float, default=900.0)
    ap.add_argument('--grades', default=','.join(GRADES))
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--seed', type=int, default=1)
    ap.add_argument('--partial', help='write the table so far to this file every 20 runs')
    args = ap.parse_args(argv)
    global TIMES
    TIMES = tuple(t for t in TIMES if t <= args.duration) or (args.duration,)
    grades = [g for g in args.grades.split(',') if g]
    for g in grades:
        coarse_sigma_deg(g)
    jobs = [(g, i, args.duration, args.seed) for i in range(args.runs) for g in grades]   # grades interleaved
    start = time.perf_counter()
    rows = {g: [] for g in grades}
    with ProcessPoolExecutor(args.workers) as pool:
        for k, (g, ours, theirs) in enumerate(pool.map(one_run, jobs, chunksize=1), 1):
            rows[g].append((None, ours, theirs))
            if k % 20 == 0:
                print(f'{k}/{len(jobs)} runs, {time.perf_counter() - start:.0f} s', file=sys.stderr,
                      flush=True)
                if args.partial:
                    Path(args.partial).write_text(table({g: r for g, r in rows.items() if r}) + '\n')
    print(table(rows))
    print(f'\n{len(jobs)} runs in {time.perf_counter() - start:.0f} s ({args.workers} workers)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
