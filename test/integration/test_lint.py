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


P = 'gyrocompass_ros'
# what each layer must not import (README, "Layout": contract <- core <- analysis <- nodes <-
# main_job, bag beside core); checked in every module of the layer and of its subpackages
FORBIDDEN = {
    'contract.py': (P, 'rclpy'),
    'core': (f'{P}.bag', f'{P}.analysis', f'{P}.nodes', f'{P}.main_job', 'rclpy'),
    'bag': (P, 'rclpy'),
    'analysis': (f'{P}.nodes', f'{P}.main_job', 'rclpy'),
    'nodes': (f'{P}.main_job',),
}


def _modules(layer: str) -> list[Path]:
    path = PACKAGE / layer
    return [path] if path.suffix == '.py' else sorted(path.rglob('*.py'))


def _in(name: str, packages) -> bool:
    return any(name == p or name.startswith(p + '.') for p in packages)


def test_the_layering_walk_sees_every_module():
    """The walk goes into subpackages (core/estimators, core/strapdown) and resolves their
    relative imports: a module two levels down importing ``..params`` is seen as core's."""
    core = {p.relative_to(PACKAGE).as_posix() for p in _modules('core')}
    assert {'core/estimators/base.py', 'core/strapdown/model.py', 'core/readings.py'} <= core
    assert 'gyrocompass_ros.core.params' in _imports(PACKAGE / 'core' / 'estimators' / 'base.py')
    walked = {p for layer in [*FORBIDDEN, 'main_job'] for p in _modules(layer)}
    assert walked | {PACKAGE / '__init__.py'} == set(PACKAGE.rglob('*.py'))


def test_imports_go_one_way():
    """No layer imports one built on it, nor (below nodes) rclpy; bag/ and contract.py
    import nothing of the project (bag's relative imports stay inside bag/)."""
    bad = {f'{p.relative_to(REPO)}: {n}' for layer, above in FORBIDDEN.items() for p in _modules(layer)
           for n in _imports(p) if _in(n, above) and not (layer == 'bag' and _in(n, [f'{P}.bag']))}
    assert not bad, sorted(bad)


A = f'{P}.analysis'
# inside analysis/ (README, "Layout"): replay and montecarlo beside each other, integrity on
# montecarlo's runs and statistics, and the commands (analysis/cli/) above them all: no module of
# analysis/ outside cli/ imports a command
ANALYSIS_FORBIDDEN = {
    f'{A}.replay': (f'{A}.montecarlo', f'{A}.integrity', f'{A}.cli'),
    f'{A}.montecarlo': (f'{A}.replay', f'{A}.integrity', f'{A}.cli'),
    f'{A}.integrity': (f'{A}.replay', f'{A}.cli'),
}


def test_analysis_subjects_import_one_way():
    """The rules of ``ANALYSIS_FORBIDDEN`` in every module of each subject (deferred imports too),
    and no module of analysis/ outside cli/ imports analysis.cli."""
    modules = {_module_name(p): p for p in _modules('analysis')}
    for subject in ANALYSIS_FORBIDDEN:
        assert any(_in(m, [subject]) for m in modules), subject      # the walk sees the subject
    bad = {f'{m}: {n}' for m, p in modules.items() for n in _module_imports(p)
           for subject, above in ANALYSIS_FORBIDDEN.items() if _in(m, [subject]) and _in(n, above)}
    bad |= {f'{m}: {n}' for m, p in modules.items() if not _in(m, [f'{A}.cli'])
            for n in _module_imports(p) if _in(n, [f'{A}.cli'])}
    assert not bad, sorted(bad)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix('').parts)
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def _module_imports(path: Path) -> set[str]:
    """Modules of the package that ``path`` imports, anywhere in it (a deferred import inside
    a function too; ``from pkg import module`` names the module), except under
    ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        test = getattr(node, 'test', None)
        if isinstance(node, ast.If) and getattr(test, 'id', getattr(test, 'attr', '')) == 'TYPE_CHECKING':
            node.body = []
    package = _module_name(path).split('.')
    if path.name != '__init__.py':
        package = package[:-1]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            here = package[:len(package) - node.level + 1]
            base = '.'.join([*here, *([node.module] if node.module else [])]) if node.level else node.module
            names.add(base)
            names.update(f'{base}.{a.name}' for a in node.names)
    return names




def _cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_module_imports_itself_through_others():
    """No import cycle among the package's modules, deferred imports counted: e.g. the
    nodes' parameter helpers import no node (ros_params imported every node for the names
    they know, and every node imported ros_params)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob('*.py')}
    graph = {m: {n for n in _module_imports(p) if n in modules and n != m} for m, p in modules.items()}
    assert f'{P}.nodes.options' in graph[f'{P}.nodes.ros_params']        # the walk sees imports
    assert _cycles(graph) == []
    assert _cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': {'a'}}) == [{'a', 'b', 'c'}]


def test_the_recorders_compression_choices_are_the_bag_writers():
    """nodes/options.py names them without importing bag.writer (mcap and rosbags)."""
    from gyrocompass_ros.bag.writer import COMPRESSIONS
    from gyrocompass_ros.nodes.options import RecorderParams

    assert RecorderParams.field_map()['compression'].metadata['choices'] == tuple(COMPRESSIONS)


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
