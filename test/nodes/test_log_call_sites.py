"""No log call site can change its severity (issue 18).

rclpy's logger remembers, per call site (function, file, line and bytecode offset), the
severity and filters of its first call, and raises ``ValueError: Logger severity cannot
be changed between calls`` when the same site logs at another one.  The alignment node
died of it: ``log = logger.warning if aligned else logger.error; log(...)`` logged an
error for a stale input before the result and a warning after it.

Two checks:

* **static** (every module of the package, ``scripts/`` and ``bench/``): a logger method
  (``debug`` ... ``fatal``) is only ever called where it is named -- never taken as a value
  (``f = logger.warning``, ``a.warning if c else a.error``, a dict of them), never chosen by
  ``getattr`` with a computed name, never ``logger.log(msg, severity)``; and the filter
  keywords (``once``, ``skip_first``, ``throttle_*``, ``name``) are constants.  The checker
  is shown to catch the old call site.
* **behavioural**: each call site that used to choose its severity is driven through both
  severities in the real node, with its logger at DEBUG so that every call registers its
  site (below the logger's level rclpy returns before the check, which is how an
  info/warning alternation stays hidden under a quiet test logger and ends a node run
  at the default INFO).
"""
import ast
import time
from pathlib import Path

import pytest

from conftest import spin_until, taken

REPO = Path(__file__).resolve().parents[2]
LEVELS = frozenset({'debug', 'info', 'warning', 'warn', 'error', 'fatal'})
FILTER_KEYWORDS = frozenset({'once', 'skip_first', 'throttle_duration_sec',
                             'throttle_time_source_type', 'name'})


LOGGER_FACTORIES = frozenset({'get_logger', 'get_child', 'getLogger'})


def _logger_names(tree) -> set[str]:
    """Names (and attribute names, e.g. ``self._log``) bound to a logger in the module:
    ``log = self.get_logger()``, ``logger = rclpy.logging.get_logger(name)``."""
    names = {'logger', '_logger', 'log', '_log'}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and _is_factory_call(node.value):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                if isinstance(target, ast.Name):
                    names.add(target.id)
                elif isinstance(target, ast.Attribute):
                    names.add(target.attr)
    return names


def _is_factory_call(node) -> bool:
    if not isinstance(node, ast.Call):
        return False
    func = node.func
    return (isinstance(func, ast.Attribute) and func.attr in LOGGER_FACTORIES
            or isinstance(func, ast.Name) and func.id in LOGGER_FACTORIES)


def dynamic_severity_sites(source: str, filename: str = '<string>') -> list[str]:
    """``file:line: why`` for every log call site whose severity or filters may change.

    A logger is a ``get_logger()``/``get_child()`` call or a name bound to one in the
    module (``log``, ``logger`` and their ``_`` forms always count); a logger reached
    otherwise (say, a parameter called ``out``) is not seen.
    """
    tree = ast.parse(source, filename)
    loggers = _logger_names(tree)

    def is_logger(node) -> bool:
        return (_is_factory_call(node)
                or isinstance(node, ast.Name) and node.id in loggers
                or isinstance(node, ast.Attribute) and node.attr in loggers)

    called = {id(node.func) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    out = []

    def flag(node, why):
        out.append(f'{filename}:{node.lineno}: {why}')

    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr in LEVELS and is_logger(node.value)
                and id(node) not in called):
            flag(node, f'logger method .{node.attr} taken as a value (its call site can log '
                       f'at any severity)')
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        if isinstance(func, ast.Name) and func.id == 'getattr' and len(node.args) >= 2:
            name = node.args[1]
            if isinstance(name, ast.Constant) and name.value in LEVELS:
                flag(node, f'getattr(..., {name.value!r}): call the method by name')
            elif is_logger(node.args[0]) and not isinstance(name, ast.Constant):
                flag(node, 'getattr(logger, <computed>): a severity chosen at run time')
        if not (isinstance(func, ast.Attribute) and is_logger(func.value)):
            continue
        if func.attr == 'log':
            flag(node, '.log(message, severity): call .info/.warning/... by name')
        if func.attr in LEVELS:
            for kw in node.keywords:
                if kw.arg in FILTER_KEYWORDS and not isinstance(kw.value, ast.Constant):
                    flag(node, f'log filter {kw.arg}= is not a constant')
    return out


def python_files():
    for folder in ('gyrocompass_ros', 'scripts', 'bench'):
        yield from sorted((REPO / folder).rglob('*.py'))
    yield from (p for p in sorted((REPO / 'scripts').iterdir())
                if p.is_file() and p.suffix == '' and p.read_text(errors='replace').startswith(
                    '#!/usr/bin/env python'))


def test_no_call_site_chooses_its_severity():
    files = list(python_files())
    assert any(p.name == 'alignment.py' for p in files)
    bad = [site for p in files
           for site in dynamic_severity_sites(p.read_text(), str(p.relative_to(REPO)))]
    assert bad == []


@pytest.mark.parametrize('snippet', [
    # the call site issue 18 found in nodes/alignment.py
    'log = self.get_logger().warning if self.aligned else self.get_logger().error\n'
    'log("x is stale")\n',
    'getattr(logger, level)(message)\n',
    'LOG = {"error": logger.error, "warning": logger.warning}\n',
    'logger.log(message, severity)\n',
    'logger.info(message, throttle_duration_sec=period)\n',
])
def test_the_checker_catches_dynamic_severities(snippet):
    assert dynamic_severity_sites(snippet)


@pytest.mark.parametrize('snippet', [
    'if aligned:\n    log.warning("stopped")\nelse:\n    log.error("stale")\n',
    'self.get_logger().info("x", once=True)\n',
    'getattr(self.estimator, "rejected", None)\n',
    'y = math.log(x) + np.log(x)\n',
])
def test_the_checker_passes_fixed_severities(snippet):
    assert dynamic_severity_sites(snippet) == []


# ---------------------------------------------------------------------------- behaviour
rclpy = pytest.importorskip('rclpy')

from rclpy.logging import LoggingSeverity  # noqa: E402



@pytest.fixture
def debug_logger():
    """debug_logger(node): the node's logger at DEBUG for the test (every call registers)."""
    loggers = []

    def make(node):
        logger = node.get_logger()
        loggers.append((logger, logger.get_effective_level()))
        logger.set_level(LoggingSeverity.DEBUG)
        return node
    yield make
    for logger, level in loggers:
        logger.set_level(level)


@pytest.mark.ros
def test_stale_before_and_after_the_result_logs_both_severities(rig, executor, debug_logger):
    """The crash of issue 18 in one node: the inputs stop before the result (ERROR 'stale',
    logged as an error), resume until aligned, stop again (WARN 'inputs stopped', logged as
    a warning from the same function).  Before the fix the second stop raised ValueError
    out of the wall timer and ended the node."""
    node, feeder = rig({'method': 'kalman_two_position', 'stale_wall_timeout_s': 0.3,
                        'stale_timeout_s': 1000.0})
    debug_logger(node)

    def feed(n):
        for _ in range(n):
            feeder.publish_model()
            assert taken(executor, node, feeder)

    feed(4)
    assert spin_until(executor, lambda: node.session.stale, 10.0), 'inputs never stale'
    assert node.result == 'aligning'
    deadline = time.monotonic() + 20.0
    while node.session.stale:                      # fed continuously, the inputs are back
        assert time.monotonic() < deadline, 'inputs never back'
        feed(1)
    while not node.aligned:
        assert node.samples < 400, 'never aligned'
        feed(1)
    assert spin_until(executor, lambda: node.session.stale, 10.0), 'inputs never stopped'
    assert node.aligned and node.diagnostic_status().level == bytes([1])    # WARN, not ERROR


@pytest.mark.ros
def test_estimator_events_log_an_error_and_a_warning(rig, executor, debug_logger):
    """A restart by design (a warning) and a lost estimate (an error) come from the same
    loop over the estimator's events."""
    node, feeder = rig({'method': 'kalman_two_position'})
    debug_logger(node)
    for _ in range(4):
        feeder.publish_model()
        assert taken(executor, node, feeder)
    for event in ('restarted at t = 1.0 s: a gap of 20.0 s', 'estimate not finite: restarted',
                  'restarted at t = 2.0 s: a gap of 20.0 s'):
        node.estimator.events.append(event)
        feeder.publish_model()
        assert taken(executor, node, feeder)
        assert node.last_restart == event


@pytest.mark.ros
def test_simulator_rate_line_logs_info_then_warning(ros_context, executor, private_ns,
                                                    debug_logger):
    """The real-time-factor line is an info line while the simulator keeps up and a warning
    when it falls short -- from one function, so both severities at the same call site
    ended the simulator."""
    from rclpy.parameter import Parameter

    from gyrocompass_ros.nodes.platform_simulator import PlatformSimulator

    sim = debug_logger(PlatformSimulator(context=ros_context, **private_ns, parameter_overrides=[
        Parameter('real_time_factor', value=1.0)]))
    executor.add_node(sim)
    assert spin_until(executor, lambda: sim.t > 0.0, 10.0)
    assert 1e-3 < sim.achieved_real_time_factor() < 1e4
    for factor in (1e-3, 1e5, 1e-3, 1e5):    # keeping up (info), short (warning), ...
        sim._pacer.factor = factor
        sim._log_rate('running')             # raised ValueError at the second call
    assert spin_until(executor, lambda: sim.t > 1.0, 10.0)
