"""Where a Monte Carlo chunk's CPU goes (prints figures; asserts nothing).

    python bench/profile_chunk.py                    # a chunk of 500 runs of each method group
    python bench/profile_chunk.py --runs 250 --groups double

Runs :func:`gyrocompass_ros.analysis.montecarlo.study.run_chunk` as the study does, with every
compiled kernel and the main Python entry points wrapped by CPU-time counters
(``time.process_time``, so other work on the machine moves the figures less than it
moves wall time; a wrapper costs about a microsecond per call, against kernels of a
millisecond).  Per group it prints each component's CPU and share of the chunk: the
platform model's step and sample (and their kernels), each estimator's update with the
kernels it calls and what is left (its Python per step), the feed loop's own
bookkeeping (recording the outputs), the reduction of the traces and the set-up
(drawing the scenario, building the model and the estimators).  Nested components are
indented; their time is part of the line above.
"""
from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from gyrocompass_ros.analysis.montecarlo import study as st  # noqa: E402
from gyrocompass_ros.core import double_fit as df  # noqa: E402
from gyrocompass_ros.core import kalman_batch as kb  # noqa: E402
from gyrocompass_ros.core import kalman_model as km  # noqa: E402
from gyrocompass_ros.core import linalg as la  # noqa: E402
from gyrocompass_ros.core import platform as pm  # noqa: E402
from gyrocompass_ros.core.estimators import base as eb  # noqa: E402
from gyrocompass_ros.core.estimators import gyrocompass as eg  # noqa: E402
from gyrocompass_ros.core.estimators import kalman as ek  # noqa: E402

GROUPS = ('kalman+single', 'double', 'kalman_two_position')

# (label, parent label, owner, attribute): what is wrapped; a kernel's label says where it is called from
COMPONENTS = [
    ('set-up: scenario', None, st, 'scenario'),
    ('set-up: model', None, pm.PlatformModel, '__init__'),
    ('platform step', None, pm.PlatformModel, 'step'),
    ('platform sample', None, pm.PlatformModel, 'sample'),
    ('estimator single', None, eg.SingleGyrocompass, 'update'),
    ('estimator double', None, eg.DoubleGyrocompass, 'update'),
    ('estimator kalman*', None, ek.KalmanEstimator, 'update'),
    ('  turn tracking', 'estimator', eb.Estimator, '_track_turn'),
    ('  motion watch', 'estimator', eb.Estimator, '_watch_motion'),
    ('  swing tracker', 'estimator', df.SwingTracker, 'update'),
    ('  position fit', 'estimator', df.PositionFit, 'update'),
    ('  kalman predict', 'estimator', ek.KalmanEstimator, '_predict'),
    ('  kalman publish', 'estimator', ek.KalmanEstimator, '_publish_estimate'),
    ('  kalman monitor', 'estimator', ek.KalmanEstimator, '_monitor'),
    ('  update_gated', 'estimator', kb, 'update_gated'),
    ('reduce', None, st, 'chunk_arrays'),
]
KERNELS = [
    ('platform kernels', pm, '_rk4_kernel'), ('platform kernels', pm, '_sample_kernel'),
    ('k: la.sandwich', la, '_sandwich_kernel'), ('k: la.rows', la, '_rows_kernel'),
    ('k: kb.update', kb, '_update_kernel'), ('k: kb.predict', kb, '_predict_kernel'),
    ('k: kb.update_gated', kb, '_update_gated_kernel'), ('k: km.two_position', km, '_two_position_kernel'),
    ('k: monitor', ek, '_monitor_kernel'), ('k: publish', ek, '_publish_kernel'),
]
for _name in ('_fit_step_kernel', '_swing_kernel'):      # kernels that exist only in some versions
    if getattr(df, _name, None) is not None:
        KERNELS.append((f'k: df.{_name.strip("_")}', df, _name))

cpu = defaultdict(float)
calls = defaultdict(int)


def _timed(label, fn):
    def wrapper(*a, **k):
        c0 = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            cpu[label] += time.process_time() - c0
            calls[label] += 1
    wrapper.__wrapped__ = fn
    return wrapper


def install():
    saved = []
    for label, _, owner, attr in COMPONENTS:
        fn = owner.__dict__[attr] if isinstance(owner, type) else getattr(owner, attr)
        saved.append((owner, attr, fn))
        setattr(owner, attr, _timed(label, fn))
    for label, mod, attr in KERNELS:
        fn = getattr(mod, attr)
        if fn is None:
            continue
        saved.append((mod, attr, fn))
        setattr(mod, attr, _timed(label, fn))
    return saved


def uninstall(saved):
    for owner, attr, fn in reversed(saved):
        setattr(owner, attr, fn)


def profile(group: str, runs: int, duration_s: float) -> None:
    task = dict(point=0, chunk=0, params={}, start=0, count=runs, seed=0, duration_s=duration_s, every=10,
                draw_biases=False, bound_deg=0.1, methods=tuple(group.split('+')))
    st.run_chunk(dict(task, count=2, duration_s=60.0))          # load the kernels
    c0 = time.process_time()
    st.run_chunk(task)
    plain = time.process_time() - c0
    cpu.clear()
    calls.clear()
    saved = install()
    try:
        c0 = time.process_time()
        st.run_chunk(task)
        total = time.process_time() - c0
    finally:
        uninstall(saved)
    steps = int(round(duration_s / 0.5))
    print(f'== {group}: {runs} runs x {duration_s:g} s; chunk CPU {plain:.2f} s uninstrumented, '
          f'{total:.2f} s instrumented ({plain * 1e6 / (runs * steps):.2f} us per run-step)')
    top = sum(v for k, v in cpu.items() if not k.startswith(' ') and not k.startswith('k:')
              and k != 'platform kernels')
    for label in [c[0] for c in COMPONENTS] + sorted({k[0] for k in KERNELS}):
        if label in cpu:
            v = cpu[label]
            print(f'  {label:24s} {v:6.2f} s {100 * v / total:5.1f} %  {calls[label]:6d} calls, '
                  f'{v * 1e6 / calls[label]:8.1f} us per call')
    print(f'  {"the feed loop and rest":24s} {total - top:6.2f} s {100 * (total - top) / total:5.1f} %')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=500)
    ap.add_argument('--duration', type=float, default=900.0)
    ap.add_argument('--groups', default=','.join(GROUPS))
    args = ap.parse_args(argv)
    for g in args.groups.split(','):
        profile(g, args.runs, args.duration)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
