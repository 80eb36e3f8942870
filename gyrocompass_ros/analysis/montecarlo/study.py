"""A Monte Carlo study in seeded chunks: streamed, resumable, the same on every engine.

A study is a grid of parameter points (:mod:`.sweep`; one point without a sweep) times
``runs`` alignments per point and method.  Run ``i`` of every point has the same seed,
drawn from ``(seed, i)`` alone (common random numbers: the curves against a swept
parameter are not blurred by different noise at each point), and its vehicle heading,
swing phase and (with ``draw_biases``) systematic errors are drawn from its own seed.

The runs of a point are cut into chunks of ``chunk`` runs; a task is one chunk of one
point for the methods that share a turn schedule.  A task is a pure function of its
description (:func:`run_chunk`): it runs the batched platform model and the estimators
through :func:`~gyrocompass_ros.core.procedure.run_alignment` and reduces the chunk's
``(T, chunk)`` traces at once to fixed-size statistics (:class:`.reduce.ErrorStats`).
Each result is written to ``OUT/chunks/`` as it arrives; a study that finds its chunk
files there skips them (resume), and the statistics are merged in chunk order from the
files, so the outputs are identical bit for bit whichever engine ran the chunks, in
whatever order, and whether or not the study was interrupted.  Memory holds the chunks
in flight and one point's merged statistics, never the runs.

Outputs in ``OUT``: ``study.json`` (the specification; a resume must match it),
``summary.json``, ``table.csv`` / ``table.parquet`` (tidy: one row per point, method and
report time), ``timeseries.csv`` (per point, method and recorded time), ``runs.csv``
(one point only: per run), ``timing.json`` (the only output that differs between two
runs of the same study) and plots.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from ...core.estimators import make_estimator
from ...core.params import AlignmentParams, PlatformParams
from ...core.platform import PlatformModel
from ...core.procedure import run_alignment
from ...core.units import DEG
from . import sweep as sweep_mod
from .reduce import chunk_arrays, ErrorStats
from .runs import scenario

FORMAT = 1
DEFAULT_REPORT_TIMES = (60.0, 120.0, 300.0, 600.0, 900.0)
DEFAULT_METHODS = ('double', 'kalman_two_position', 'kalman', 'single')
COST = {'kalman_two_position': 4.0, 'strapdown_kalman': 6.0, 'strapdown_coarse': 4.0}   # relative CPU per run

# limit(params, method, t_s) -> heading sigma limit [deg] or None: the project's covariance limit
LimitFn = Callable[[dict, str, float], Optional[float]]


class StudyError(ValueError):
    """The study cannot run as asked (one line)."""


def schedule_groups(methods) -> list[tuple[str, ...]]:
    """Methods that can share one model run: those that never turn go together, and the strapdown
    ones (the IMU model turns on its own schedule)."""
    from ...core.strapdown.params import STRAPDOWN_METHODS
    still = tuple(m for m in methods if m in ('kalman', 'single'))
    strap = tuple(m for m in methods if m in STRAPDOWN_METHODS)
    return ([still] if still else []) + ([strap] if strap else []) + [
        (m,) for m in methods if m not in still and m not in strap]


def run_chunk(task: dict) -> dict:
    """One task: a chunk of runs of one point for a group of methods -> arrays to store.

    A pure function of ``task`` (what makes the study engine-independent).
    """
    from ...core.strapdown.params import STRAPDOWN_METHODS
    if task['methods'][0] in STRAPDOWN_METHODS:
        from .strapdown_study import run_strapdown_chunk
        return run_strapdown_chunk(task)
    t0, c0 = time.perf_counter(), time.process_time()
    params = task['params']
    base = PlatformParams.from_mapping(params, unknown='ignore')
    ap = AlignmentParams.from_mapping(params, unknown='ignore')
    runs = scenario(base, task['count'], task['seed'], ap if task['draw_biases'] else None, task['start'])
    model = PlatformModel(runs)
    traces, _ = run_alignment(model, [make_estimator(ap, len(runs), m) for m in task['methods']],
                              task['duration_s'], record_every=task['every'])
    return chunk_arrays(task, traces, [r.vehicle_heading_deg for r in runs],
                        [r.swing_phase_deg for r in runs], t0, c0)


# ---------------------------------------------------------------------- the study
@dataclass
class StudySpec:
    """Everything that determines a study's results (saved as ``study.json``)."""
    runs: int = 1000
    methods: tuple = DEFAULT_METHODS
    duration_s: float = 900.0
    seed: int = 0
    chunk: int = 500
    every: int = 10
    params: dict = field(default_factory=dict)
    sweep: tuple = ()
    draw_biases: bool = False
    bound_deg: float = 0.1
    report_times: tuple = DEFAULT_REPORT_TIMES

    def to_json(self) -> dict:
        d = asdict(self)
        d.update(methods=list(self.methods), sweep=list(self.sweep), report_times=list(self.report_times),
                 format=FORMAT)
        return d

    def grid(self) -> tuple[list[str], list[dict]]:
        return sweep_mod.expand_grid(self.sweep, self.params)

    def check(self) -> None:
        from ...core.params import METHODS as PLATFORM
        from ...core.strapdown.params import STRAPDOWN_METHODS
        METHODS = PLATFORM + STRAPDOWN_METHODS
        bad = [m for m in self.methods if m not in METHODS]
        if bad or not self.methods:
            raise StudyError(f"unknown method '{bad[0] if bad else ''}' (of {', '.join(METHODS)})")
        for name, v, ok in (('runs', self.runs, self.runs >= 1), ('chunk', self.chunk, self.chunk >= 1),
                            ('every', self.every, self.every >= 1),
                            ('duration', self.duration_s, self.duration_s > 0)):
            if not ok:
                raise StudyError(f'--{name} {v}: must be positive')

    def tasks(self, points: list[dict]) -> list[dict]:
        out = []
        for pi, params in enumerate(points):
            for c, start in enumerate(range(0, self.runs, self.chunk)):
                for g in schedule_groups(self.methods):
                    out.append(dict(point=pi, chunk=c, methods=g, params=params, start=start,
                                    count=min(self.chunk, self.runs - start), seed=self.seed,
                                    duration_s=self.duration_s, every=self.every,
                                    draw_biases=self.draw_biases, bound_deg=self.bound_deg))
        return out


def chunk_path(out: Path, task: dict) -> Path:
    return out / 'chunks' / f"p{task['point']:04d}_c{task['chunk']:05d}_{'+'.join(task['methods'])}.npz"


def _save_atomic(path: Path, arrays: dict) -> None:
    tmp = path.with_suffix('.tmp.npz')
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def _prepare(out: Path, spec: StudySpec, fresh: bool) -> None:
    out.mkdir(parents=True, exist_ok=True)
    spec_file = out / 'study.json'
    want = json.dumps(spec.to_json(), indent=2, sort_keys=True)
    if fresh and (out / 'chunks').exists():
        shutil.rmtree(out / 'chunks')
    if spec_file.exists() and not fresh:
        have = spec_file.read_text()
        if have != want:
            try:
                old = json.loads(have)
                diff = sorted(k for k in set(old) | set(spec.to_json())
                              if old.get(k) != spec.to_json().get(k))
            except ValueError:
                diff = ['study.json unreadable']
            raise StudyError(f"{out} holds a different study ({', '.join(diff)} differ); "
                             f"use another --out or --fresh")
    spec_file.write_text(want)
    (out / 'chunks').mkdir(exist_ok=True)


def run_study(spec: StudySpec, out: Path | None, engine=None, progress: bool = True,
              limit: LimitFn | None = None, plots: bool = True, fresh: bool = False,
              stop_after: int | None = None) -> dict:
    """Run (or resume) ``spec`` on ``engine`` and write its outputs to ``out``; the summary.

    ``out=None`` uses a temporary directory (nothing is kept).  ``stop_after`` stops
    after that many new chunks (what an interruption leaves; used by the tests).
    """
    from .engines import LocalEngine
    spec.check()
    names, points = spec.grid()
    engine = engine or LocalEngine()
    if out is None:
        with tempfile.TemporaryDirectory(prefix='montecarlo_') as tmp:
            return run_study(spec, Path(tmp), engine, progress, limit, plots=False, stop_after=stop_after)
    out = Path(out)
    _prepare(out, spec, fresh)
    tasks = spec.tasks(points)
    pending = [t for t in tasks if not chunk_path(out, t).exists()]
    # longest first (the two-position filter costs ~4x a chunk of the others), so the last
    # tasks to finish are short ones; the order of running never changes a result
    pending.sort(key=lambda t: -t['count'] * sum(COST.get(m, 1.0) for m in t['methods']))
    weight = lambda t: t['count'] * len(t['methods'])       # noqa: E731  (run-method pairs)
    t_wall = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=sum(map(weight, tasks)), initial=sum(map(weight, tasks)) - sum(map(weight, pending)),
                   unit='run', desc='montecarlo', dynamic_ncols=True, smoothing=0.1)
    done_now = 0
    try:
        if pending:
            results = engine.map_unordered(run_chunk, pending)
            for i, result in results:
                _save_atomic(chunk_path(out, pending[i]), result)
                done_now += 1
                if bar is not None:
                    bar.update(weight(pending[i]))
                if stop_after is not None and done_now >= stop_after:
                    results.close()
                    break
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t_wall
    if done_now < len(pending):
        return {'complete': False, 'chunks_done': len(tasks) - len(pending) + done_now, 'chunks': len(tasks)}
    return finish(spec, out, names, points, limit, plots,
                  timing={'wall_s': wall, 'chunks_run': done_now, 'chunks_resumed': len(tasks) - len(pending),
                          'engine': engine.describe(), **peak_rss_mib()})


def run(n: int, methods, duration_s: float, seed: int, block: int, every: int, params: dict,
        out: Path | None, plots: bool = True, progress=False, draw_biases: bool = False,
        sweep=(), engine=None, limit=None, report_times=DEFAULT_REPORT_TIMES) -> dict:
    """The whole study (``block`` runs per chunk); returns the summary (files in ``out`` if given).

    ``montecarlo``'s options as keyword arguments (the tests' and benchmarks' short form of
    :func:`run_study`; one worker process unless ``engine`` is given)."""
    from .engines import make_engine
    spec = StudySpec(runs=n, methods=tuple(methods), duration_s=duration_s, seed=seed, chunk=block,
                     every=every,
                     params=dict(params), sweep=tuple(sweep), draw_biases=draw_biases,
                     report_times=tuple(report_times))
    return run_study(spec, out, engine=engine or make_engine(None, 1), progress=progress is True,
                     limit=limit, plots=plots)


def peak_rss_mib() -> dict:
    """Peak resident memory of this process and of its largest finished child (local workers) [MiB]."""
    import resource
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {'peak_rss_mib': round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            'peak_rss_largest_child_mib': round(children.ru_maxrss / 1024, 1)}


# ---------------------------------------------------------------------- merging and outputs
def merge_point(spec: StudySpec, out: Path, pi: int, params: dict) -> tuple[dict, float, dict]:
    """Statistics of point ``pi`` merged in chunk order from its files; and its CPU time."""
    acc: dict[str, ErrorStats] = {}
    cpu = dict.fromkeys(spec.methods, 0.0)
    for task in spec.tasks([params]):
        task['point'] = pi
        with np.load(chunk_path(out, task)) as z:
            for m in task['methods']:
                s = ErrorStats.from_arrays(z, f'{m}/')
                acc[m] = s if m not in acc else acc[m].merge(s)
                cpu[m] += float(z['cpu_s']) / len(task['methods'])
    return acc, sum(cpu.values()), cpu


def summarise(s: ErrorStats, report_times, limit: LimitFn | None, params: dict, method: str) -> dict:
    """Figures of one method at one point (the JSON summary's entry)."""
    lo, hi = s.nees_bounds()
    p50, p95, mx = s.percentile(50.0), s.percentile(95.0), s.max_abs
    rms, sig, nees, w3 = s.rms(), s.sigma_rms(), s.nees(), s.within_3sigma()
    below = np.flatnonzero(p95 <= s.bound)
    fin = lambda v: float(v) if np.isfinite(v) else None        # noqa: E731  (JSON: never / none)
    res = {'runs': s.n,
           # per run: the time after which |error| stays within the bound to the end
           'time_to_0.1deg_p95_s': fin(s.time_to_bound_percentile(95.0)),
           'time_to_0.1deg_p50_s': fin(s.time_to_bound_percentile(50.0)),
           # over runs: the first time the 95th-percentile error is within the bound
           'p95_within_0.1deg_from_s': float(s.t[below[0]]) if below.size else None,
           'nees_bounds_95': [lo, hi], 'at': {}}
    for t in report_times:
        k = int(np.searchsorted(s.t, t - 1e-9))
        if k >= s.t.size:
            continue
        n = None if not np.isfinite(nees[k]) else float(nees[k])
        lim = limit(params, method, float(s.t[k])) if limit is not None else None
        res['at'][f'{t:g}'] = {
            'p50_deg': fin(p50[k] / DEG), 'p95_deg': fin(p95[k] / DEG), 'max_deg': fin(mx[k] / DEG),
            'rms_deg': fin(rms[k] / DEG), 'sigma_rms_deg': fin(sig[k] / DEG), 'nees': n,
            'nees_inside': None if n is None else bool(lo <= n <= hi),
            'within_3sigma': float(w3[k]),
            'limit_sigma_deg': None if lim is None else float(lim)}
    return res


TABLE_COLUMNS = ('method', 't_s', 'runs', 'p50_deg', 'p95_deg', 'max_deg', 'rms_deg', 'sigma_rms_deg', 'nees',
                 'nees_lo', 'nees_hi', 'nees_inside', 'within_3sigma', 'time_to_0.1deg_p50_s',
                 'time_to_0.1deg_p95_s', 'p95_within_0.1deg_from_s', 'limit_sigma_deg')
SERIES_COLUMNS = ('method', 't_s', 'p50_deg', 'p95_deg', 'max_deg', 'rms_deg', 'sigma_rms_deg', 'nees',
                  'within_3sigma')


def _fmt(v) -> str:
    if v is None:
        return ''
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float):
        return f'{v:.6g}' if np.isfinite(v) else ('inf' if v > 0 else ('nan' if np.isnan(v) else '-inf'))
    return str(v)


def finish(spec: StudySpec, out: Path, names, points, limit, plots, timing) -> dict:
    """Merge every point, write the tables, summary and plots; return the summary."""
    rows, series, summary_points, cpu_total = [], [], [], {}
    for pi, params in enumerate(points):
        acc, _, cpu = merge_point(spec, out, pi, params)
        swept = {n: params[n] for n in names}
        methods = {}
        for m in spec.methods:
            s = acc[m]
            ms = summarise(s, spec.report_times, limit, params, m)
            methods[m] = ms
            cpu_total[m] = cpu_total.get(m, 0.0) + cpu[m]
            for t, a in ms['at'].items():
                rows.append(dict(swept, method=m, t_s=float(t), runs=s.n, p50_deg=a['p50_deg'],
                                 p95_deg=a['p95_deg'], max_deg=a['max_deg'], rms_deg=a['rms_deg'],
                                 sigma_rms_deg=a['sigma_rms_deg'], nees=a['nees'],
                                 nees_lo=ms['nees_bounds_95'][0],
                                 nees_hi=ms['nees_bounds_95'][1], nees_inside=a['nees_inside'],
                                 within_3sigma=a['within_3sigma'], **{
                                     'time_to_0.1deg_p50_s': ms['time_to_0.1deg_p50_s'],
                                     'time_to_0.1deg_p95_s': ms['time_to_0.1deg_p95_s'],
                                     'p95_within_0.1deg_from_s': ms['p95_within_0.1deg_from_s'],
                                     'limit_sigma_deg': a['limit_sigma_deg']}))
            cols = [s.percentile(50.0) / DEG, s.percentile(95.0) / DEG, s.max_abs / DEG, s.rms() / DEG,
                    s.sigma_rms() / DEG, s.nees(), s.within_3sigma()]
            for k, t in enumerate(s.t):
                series.append([*swept.values(), m, float(t), *(float(c[k]) for c in cols)])
        summary_points.append({'params': swept, 'methods': methods})
        del acc
    summary = {'runs': spec.runs, 'seed': spec.seed, 'duration_s': spec.duration_s,
               'biases_drawn_from_priors': spec.draw_biases, 'swept': names,
               'percentile_resolution': 'histogram, 100 bins per decade (within 1.2%)',
               'points': summary_points}
    if len(points) == 1:
        summary['methods'] = summary_points[0]['methods']
    (out / 'summary.json').write_text(json.dumps(summary, indent=2))
    columns = [*names, *TABLE_COLUMNS]
    _write_csv(out / 'table.csv', columns, [[r.get(c) for c in columns] for r in rows])
    _write_parquet(out / 'table.parquet', [*names, *TABLE_COLUMNS], rows)
    _write_csv(out / 'timeseries.csv', [*names, *SERIES_COLUMNS], series)
    if len(points) == 1:                              # per run: streamed from the chunk files
        _write_csv(out / 'runs.csv', RUNS_COLUMNS, iter_runs(spec, out, points[0]))
    timing = dict(timing, cpu_s={m: round(v, 3) for m, v in cpu_total.items()})
    (out / 'timing.json').write_text(json.dumps(timing, indent=2))
    summary['timing'] = timing
    if plots:
        from . import study_plots
        runs = (lambda n: iter_runs(spec, out, points[0], n)) if len(points) == 1 else None
        summary['plots'] = [str(p) for p in study_plots.plot_study(out, names, rows, series, runs, spec,
                                                                  limit is not None)]
    return summary


RUNS_COLUMNS = ('method', 'run', 'heading_deg', 'swing_phase_deg', 'final_error_deg', 'final_sigma_deg',
                'time_to_0.1deg_s')


def iter_runs(spec: StudySpec, out: Path, params: dict, max_runs: int | None = None):
    """Per-run rows (``RUNS_COLUMNS``) of one point, method by method, streamed chunk by chunk."""
    for m in spec.methods:
        for task in spec.tasks([params]):
            if m not in task['methods'] or (max_runs is not None and task['start'] >= max_runs):
                continue
            with np.load(chunk_path(out, task)) as z:       # each array read once (a read decompresses)
                cols = [z['heading_deg'], z['swing_phase_deg'], z[f'{m}/final_error'] / DEG,
                        z[f'{m}/final_sigma'] / DEG, z[f'{m}/time_to_bound']]
            for j in range(task['count']):
                yield [m, task['start'] + j, *(float(c[j]) for c in cols)]


def _write_csv(path: Path, header, rows) -> None:
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([_fmt(v) for v in r])


def _write_parquet(path: Path, columns, rows) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    data = {c: [r.get(c) for r in rows] for c in columns}
    pq.write_table(pa.table(data), path)
