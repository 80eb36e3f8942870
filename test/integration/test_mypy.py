"""mypy over core/ and contract.py (as demo_nodes_py's test_mypy.py does for its package).

mypy (pinned in requirements.txt) runs with the ``[mypy]`` section of setup.cfg on every
module of ``gyrocompass_ros/core`` and on ``contract.py``; nothing is excluded.  The files
in :data:`OWED` still have errors (attributes that are None until first use, typed without
``Optional``; the strapdown estimators' parameters against the common ``Estimator``).
Any error in another file fails, and so does a file of :data:`OWED` that has none left --
then it leaves the list, which only shrinks.
"""
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TARGETS = ('gyrocompass_ros/core', 'gyrocompass_ros/contract.py')
OWED = {
    # Optional attributes set on first use (None until then) in the Kalman core and double
    'gyrocompass_ros/core/double_fit.py', 'gyrocompass_ros/core/estimators/base.py',
    'gyrocompass_ros/core/estimators/gyrocompass.py', 'gyrocompass_ros/core/limit.py',
    'gyrocompass_ros/core/platform.py',
    # strapdown: StrapdownEstimator's params typed as AlignmentParams, Optional attributes
    'gyrocompass_ros/core/strapdown/coarse.py', 'gyrocompass_ros/core/strapdown/estimators.py',
    'gyrocompass_ros/core/strapdown/integrate.py', 'gyrocompass_ros/core/strapdown/model.py',
}


def test_mypy_finds_nothing_but_what_is_owed():
    proc = subprocess.run([sys.executable, '-m', 'mypy', *TARGETS],
                          cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr          # 2: mypy itself failed
    errors = [line for line in proc.stdout.splitlines() if re.match(r'^\S+\.py:\d+: error:', line)]
    files = {line.split(':', 1)[0] for line in errors}
    assert not files - OWED, '\n'.join(e for e in errors if e.split(':', 1)[0] not in OWED)
    assert not OWED - files, f'no errors left in {sorted(OWED - files)}: take them off OWED'
