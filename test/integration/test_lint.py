"""Lint and layering: what an ament_python package's flake8 test would catch, and the
import rules of the layout (README, "Layout").

``ruff`` (pinned in requirements.txt) runs with the repository's ``ruff.toml``: pyflakes,
pycodestyle, single-quote strings, comprehensions, lines up to 110 characters.
"""
import ast
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / 'gyrocompass_ros'
ROS_FREE = ('core', 'bag', 'analysis')


def test_ruff_finds_nothing():
    proc = subprocess.run([sys.executable, '-m', 'ruff', 'check', '--no-cache', '--output-format',
                           'concise', '.'], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def _imports(path: Path) -> set[str]:
    """Absolute names of the modules a file imports (relative imports resolved)."""
    parts = list(path.relative_to(REPO).with_suffix('').parts)
    package = parts[:-1]              # a module's package, or an __init__'s own
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                names.add('.'.join([*base, node.module] if node.module else base))
            else:
                names.add(node.module)
    return names


def test_core_imports_nothing_above_it():
    """core imports neither ROS nor the layers built on it (bag, analysis, nodes, main job)."""
    above = ('gyrocompass_ros.bag', 'gyrocompass_ros.analysis', 'gyrocompass_ros.nodes',
             'gyrocompass_ros.main_job', 'rclpy')
    bad = {f'{p.relative_to(REPO)}: {n}' for p in (PACKAGE / 'core').rglob('*.py') for n in _imports(p)
           if n.startswith(above)}
    assert not bad, sorted(bad)


def test_contract_imports_nothing_of_the_project():
    assert not {n for n in _imports(PACKAGE / 'contract.py') if n.startswith(('gyrocompass_ros', 'rclpy'))}


def test_core_bag_and_analysis_never_import_rclpy():
    """Importing every module of core, bag and analysis loads no rclpy (a fresh interpreter)."""
    code = f"""
import importlib, json, pkgutil, sys
for sub in {ROS_FREE!r}:
    pkg = importlib.import_module('gyrocompass_ros.' + sub)
    for info in pkgutil.walk_packages(pkg.__path__, f'gyrocompass_ros.{{sub}}.'):
        importlib.import_module(info.name)
import gyrocompass_ros.contract
print(json.dumps(sorted(m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.'))))
"""
    proc = subprocess.run([sys.executable, '-c', code], cwd=REPO, capture_output=True, text=True,
                          timeout=300, env={'MPLBACKEND': 'Agg', **os.environ})
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.splitlines()[-1]) == []
