"""The warm-up makes every kernel a run uses before the run (issue 17: a node was matched,
and fed, while it still compiled its kernels at its first sample)."""
import json
import subprocess
import sys

import pytest

pytest.importorskip('numba')

# In a fresh process (kernels compiled or loaded in this one would hide a gap): warm up
# what a node warms up, then run a whole alignment on the model; the run must not
# compile or load a single kernel signature more.
SCRIPT = r"""
import json, sys
from gyrocompass_ros.core.estimators import make_estimator
from gyrocompass_ros.core.params import AlignmentParams, PlatformParams
from gyrocompass_ros.core.platform import PlatformModel
from gyrocompass_ros.core.procedure import model_samples, run_alignment
from gyrocompass_ros.core.warmup import kernel_counts, warm_up_estimator, warm_up_platform

what = sys.argv[1]
platform = warm_up_platform(PlatformParams())
warm = platform if what == 'platform' else warm_up_estimator(AlignmentParams(method=what))
before = kernel_counts()
if what == 'platform':
    model = PlatformModel(PlatformParams())
    for k, _ in enumerate(model_samples(model, 200)):
        if k == 10:
            model.command_index()
else:
    run_alignment(PlatformModel(PlatformParams()), make_estimator(AlignmentParams(method=what)), 930.0)
after = kernel_counts()
print(json.dumps(dict(warm=[warm.loaded, warm.compiled], run=[a - b for a, b in zip(after, before)])))
"""

CASES = ('double', 'kalman_two_position', 'kalman', 'platform')


def test_a_warmed_up_run_makes_no_kernel():
    procs = {case: subprocess.Popen([sys.executable, '-c', SCRIPT, case], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True) for case in CASES}
    for case, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-2000:]
        counts = json.loads(out.strip().splitlines()[-1])
        assert sum(counts['warm']) > 0, f'{case}: the warm-up touched no kernel'
        assert counts['run'] == [0, 0], f'{case}: the run loaded/compiled {counts["run"]} kernels more'

