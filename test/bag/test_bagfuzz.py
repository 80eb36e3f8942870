"""The bag tools over corrupted bags (issue 18): bench/bagfuzz.py with a fixed seed and few
variants (bit flips, truncations, length fields, a killed recording, metadata lies, FIFOs,
directories, devices, and the issue's own findings first).  Every tool -- the reader,
recover, analyze --no-plots and the player -- must end within its deadline with one
error line or a correct result: no traceback, no hang, no error of several lines, no
recovered message the bag did not have, no result that differs from the uncorrupted
bag's unless the variant changed what the bag is.  ``python bench/bagfuzz.py`` runs
hundreds."""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
VARIANTS = 30
SEED = 18
HAVE_ROS = importlib.util.find_spec('rclpy') is not None
TOOLS = ('reader', 'recover', 'analyze') + (('player',) if HAVE_ROS else ())

pytestmark = [pytest.mark.ros] if HAVE_ROS else []


@pytest.fixture(scope='module')
def tally(tmp_path_factory):
    out = tmp_path_factory.mktemp('bagfuzz') / 'tally.json'
    proc = subprocess.run([sys.executable, str(REPO / 'bench' / 'bagfuzz.py'), '-n', str(VARIANTS),
                           '--seed', str(SEED), '--workers', '2', '--tools', ','.join(TOOLS),
                           '--json', str(out)], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return json.loads(out.read_text())


def test_every_tool_ends_with_one_error_line_or_a_correct_result(tally):
    assert tally['problems'] == [], '\n'.join(
        f"{r['outcome']}: {r['tool']} on {r['kind']}: {r['variant']}: {r['line']}" for r in tally['problems'])
    assert set(tally['by_tool']) == set(TOOLS)
    assert all(sum(c.values()) == VARIANTS for c in tally['by_tool'].values())


def test_the_plan_covers_every_kind_of_corruption(tally):
    assert set(tally['kinds']) == {'issue 18', 'bit flip', 'byte run', 'truncation', 'length field',
                                   'killed', 'metadata lie', 'special file'}


def outcomes(tally, variant_start):
    return {r['tool']: r['outcome'] for r in tally['results'] if r['variant'].startswith(variant_start)}


def test_the_findings_of_issue_18(tally):
    fifo = outcomes(tally, 'metadata.yaml names data.bin, a FIFO')
    assert fifo == dict.fromkeys(TOOLS, 'error')                # was a hang
    assert outcomes(tally, 'a flipped byte in the header record length')['recover'] == 'ok'  # MemoryError
    assert outcomes(tally, 'a flipped byte in the first chunk')['recover'] == 'partial'     # 1 of 5711
    assert outcomes(tally, 'an unlisted copy') == dict.fromkeys(TOOLS, 'ok')              # doubled
    assert outcomes(tally, 'metadata claims 99999') == dict.fromkeys(TOOLS, 'ok')


def test_damage_is_never_read_as_data(tally):
    """A corrupted data file is refused by the reader, analyze and the player, or read
    exactly; recover brings back a subset of the original's messages."""
    damaged = [r for r in tally['results']
               if r['kind'] in ('bit flip', 'byte run', 'truncation', 'length field', 'killed')]
    assert damaged
    for r in damaged:
        allowed = {'ok', 'partial', 'error'} if r['tool'] == 'recover' else {'ok', 'error'}
        assert r['outcome'] in allowed, r
    assert any(r['tool'] == 'recover' and r['outcome'] == 'partial' for r in damaged)
