"""ROS parameters declared from a schema dataclass (``gyrocompass_ros.core.params``).

The schema is the single source of names, units, ranges and validation; this module
only translates it for rclpy:

* :func:`descriptor` turns a field's metadata into a ``ParameterDescriptor``
  (description with unit, ``FloatingPointRange``/``IntegerRange`` for closed ranges,
  ``additional_constraints`` for open bounds, one-sided bounds and choices,
  ``read_only``);
* :func:`declare_schema` declares every field on a node, reads the values back into
  the dataclass (raising :class:`~gyrocompass_ros.core.params.ParameterError` that
  names the parameter for a bad start-up value) and installs a validator so values
  set later are refused unless the dataclass accepts them;
* :func:`read_schema` builds the dataclass from the node's current values.

Example
-------
>>> params = declare_schema(node, PlatformParams)          # doctest: +SKIP
>>> later = read_schema(node, PlatformParams)              # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable, TypeVar

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from gyrocompass_ros.core.schema import ParameterError, check_value

S = TypeVar('S')


def _is_float(f: dataclasses.Field) -> bool:
    return f.type in ('float', float)


def _is_array(f: dataclasses.Field) -> bool:
    """A string-array field (a tuple default, e.g. the recorder's ``topics``)."""
    return isinstance(f.default, tuple)


def _default(f: dataclasses.Field):
    """The field's default with the type ROS must see (``1`` of a float field is ``1.0``)."""
    return float(f.default) if _is_float(f) else f.default


def _ros_type(f: dataclasses.Field) -> Parameter.Type:
    if _is_array(f):
        return Parameter.Type.STRING_ARRAY
    return Parameter.Type.from_parameter_value(_default(f))


def _constraints(m: dict) -> str:
    """Human-readable constraints of a field: bounds (open or one-sided) and choices."""
    if m.get('choices') is not None:
        return 'one of: ' + ', '.join(m['choices'])
    bounds = []
    if m.get('min') is not None:
        bounds.append(f"{'>' if m.get('min_open') else '>='} {m['min']}")
    if m.get('max') is not None:
        bounds.append(f"{'<' if m.get('max_open') else '<='} {m['max']}")
    return ' and '.join(bounds)


def descriptor(f: dataclasses.Field) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of schema field ``f``.

    A range is attached only when both bounds are given (rclpy's ranges are closed
    and two-sided); the schema's validator enforces open and one-sided bounds, which
    ``additional_constraints`` states for the user.
    """
    m = f.metadata
    unit = m.get('unit')
    desc = ParameterDescriptor(
        name=f.name,
        type=_ros_type(f).value,
        description=f"{m.get('description', '')} [{unit}]" if unit else m.get('description', ''),
        additional_constraints=_constraints(m),
        read_only=bool(m.get('read_only')),
        # schemas that take 1 for 1.0 (the recorder's and player's, as before) type
        # their floats dynamically; the schema coerces and checks the value
        dynamic_typing=_is_float(f) and bool(m.get('int_as_float')),
    )
    lo, hi = m.get('min'), m.get('max')
    if lo is not None and hi is not None and m.get('choices') is None:
        if _is_float(f):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo), to_value=float(hi), step=0.0)]
        elif f.type in ('int', int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
    return desc


def _value(node: Node, f: dataclasses.Field):
    if _is_array(f):      # a string array declared without a value is "not set": empty
        value = node.get_parameter_or(f.name, Parameter(f.name, value=None)).value
        return tuple(value) if value is not None else f.default
    return node.get_parameter(f.name).value


def read_schema(node: Node, schema: type[S]) -> S:
    """Build ``schema`` from the current values of its parameters on ``node``."""
    return schema(**{f.name: _value(node, f) for f in dataclasses.fields(schema)})


def validator(node: Node, schema: type[S]) -> Callable[[list[Parameter]], SetParametersResult]:
    """An on-set-parameters callback that accepts a change only if ``schema`` accepts it.

    The dataclass is constructed from the node's current values with the change
    applied, so per-field ranges and cross-field checks both apply; the refusal
    reason is the schema's message, which names the parameter.  Parameters that
    are not fields of ``schema`` are left to other callbacks.
    """
    names = {f.name for f in dataclasses.fields(schema)}

    def validate(parameters: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters if p.name in names}
        if changes:
            try:
                dataclasses.replace(read_schema(node, schema), **changes)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    return validate


def _refused_value(node: Node, name: str):
    """The start-up value of ``name`` that its descriptor refused.

    rclpy keeps overrides private, so the parameter is declared untyped for a moment
    to read the value for the error message.
    """
    value = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True)).value
    node.undeclare_parameter(name)
    return value


def declare_schema(node: Node, schema: type[S]) -> S:
    """Declare every field of ``schema`` as a parameter of ``node`` and return the values.

    Values come from the overrides (``--params-file``, ``-p``, ``parameter_overrides``)
    or the schema defaults.  A field already declared (a name two schemas of one node
    share) is kept as it is.  Afterwards every change is validated by
    :func:`validator`.

    Raises
    ------
    ParameterError
        A start-up value is refused (wrong type, out of range, or rejected by the
        schema); the message names the parameter.
    """
    for f in dataclasses.fields(schema):
        if node.has_parameter(f.name):
            continue
        try:
            default = Parameter.Type.STRING_ARRAY if _is_array(f) else _default(f)
            node.declare_parameter(f.name, default, descriptor(f))
        except InvalidParameterTypeException:
            value = _refused_value(node, f.name)
            want = Parameter.Type.from_parameter_value(_default(f)).name.lower()
            got = Parameter.Type.from_parameter_value(value).name.lower()
            hint = f' (write {float(value)!r})' if _is_float(f) and isinstance(value, int) else ''
            raise ParameterError(f.name, value, f'must be of type {want}, got {got}{hint}') from None
        except InvalidParameterValueException as exc:
            value = _refused_value(node, f.name)
            check_value(f, value)           # raises with the schema's message
            raise ParameterError(f.name, value, str(exc)) from None
    values = read_schema(node, schema)
    node.add_on_set_parameters_callback(validator(node, schema))
    return values


# ---------------------------------------------------------------------------- usage
def _ros_type_name(f: dataclasses.Field) -> str:
    return _ros_type(f).name.lower().replace('_array', '[]')


def usage(executable: str, summary: str, schemas) -> str:
    """The ``--help`` text of a node: how to run it and every parameter of ``schemas``
    with its type, default, unit and admissible values (from the schema)."""
    lines = [f'usage: ros2 run gyrocompass_ros {executable} [-h] '
             '[--ros-args [--params-file FILE] [-p NAME:=VALUE ...] [-r FROM:=TO ...]]',
             '', summary.strip(), '',
             'Parameters (set with -p NAME:=VALUE or in a params file; floats need a '
             'decimal point unless noted):']
    seen = set()
    for schema in schemas:
        for f in dataclasses.fields(schema):
            if f.name in seen:
                continue
            seen.add(f.name)
            m = f.metadata
            default = list(f.default) if _is_array(f) else _default(f)
            head = f'  {f.name} ({_ros_type_name(f)}, default {default!r}'
            if m.get('unit') and m['unit'] != '1':
                head += f", unit {m['unit']}"
            if constraints := _constraints(m):
                head += f', {constraints}'
            if m.get('read_only'):
                head += ', read-only'
            if m.get('int_as_float'):
                head += ', integers accepted'
            lines.append(head + ')')
            lines.append(f"      {m.get('description', '')}")
    lines += ['', 'Standard: use_sim_time (bool, default False): follow /clock.',
              'Stops cleanly (exit 0) on SIGINT or SIGTERM; a refused parameter is one error '
              'line and exit status 1.']
    return '\n'.join(lines) + '\n'


def wants_help(args=None) -> bool:
    """True if ``-h``/``--help`` is among the non-ROS arguments (``sys.argv`` by default)."""
    import sys

    args = sys.argv[1:] if args is None else list(args)
    in_ros = False
    for token in args:
        if token == '--ros-args':
            in_ros = True
        elif token == '--':
            in_ros = False
        elif not in_ros and token in ('-h', '--help'):
            return True
    return False


# ---------------------------------------------------------------------------- unknown keys
STANDARD_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})
STANDARD_PREFIXES = ('qos_overrides.',)


def known_parameters() -> frozenset[str]:
    """Every parameter name of every gyrocompass_ros node (a ``/**`` section serves them all)."""
    from gyrocompass_ros.nodes import (alignment, imu_simulator, platform_simulator, player, recorder,
                                       strapdown_alignment)

    names = set(STANDARD_PARAMETERS)
    for node_class in (platform_simulator.PlatformSimulator, alignment.AlignmentNode,
                       recorder.Recorder, player.Player, imu_simulator.ImuSimulator,
                       strapdown_alignment.StrapdownAlignmentNode):
        for schema in node_class.SCHEMAS:
            names.update(f.name for f in dataclasses.fields(schema))
    return frozenset(names)


def warn_unknown_parameters(node: Node) -> list[str]:
    """Warn once per parameter given to ``node`` (params file section for the node or
    ``/**``, ``-p``, ``parameter_overrides``) that no gyrocompass_ros node declares,
    e.g. a misspelt ``lattitude_deg``; return the names.

    rclpy keeps the overrides that reached the node (every matching params-file
    section and ``-p``) in ``Node._parameter_overrides``; a name this node did not
    declare is fine if another of our nodes does (a ``/**`` section configures them
    all), and unknown otherwise.
    """
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    known = known_parameters()
    unknown = sorted(name for name in overrides
                     if not node.has_parameter(name) and name not in known
                     and not name.startswith(STANDARD_PREFIXES))
    for name in unknown:
        node.get_logger().warning(
            f"unknown parameter '{name}' ignored: no gyrocompass_ros node has it "
            f"(misspelt? see {node.get_name()} --help)")
    return unknown


# ---------------------------------------------------------------------------- running
SIGNAL_POLL_S = 0.1      # longest wait before a SIGINT/SIGTERM is noticed


class StopSignals:
    """SIGINT/SIGTERM set :attr:`stop` instead of interrupting whatever runs.

    rclpy's own handlers shut the context down at once, from the signal: a timer or
    callback in flight then fails (``publisher's context is invalid``).  With these,
    the spin loop notices the event between callbacks and the node is destroyed
    before the context is shut down.  While :attr:`interrupting` is set (no spin loop
    yet, e.g. a node constructor reading a bag), a signal raises KeyboardInterrupt as
    well, so nothing that blocks there outlives it.  The previous handlers come back
    on exit.
    """

    def __init__(self):
        import threading

        self.stop = threading.Event()
        self.interrupting = False
        self._previous = {}

    def _handle(self, *_) -> None:
        self.stop.set()
        if self.interrupting:
            raise KeyboardInterrupt

    def __enter__(self) -> 'StopSignals':
        import signal

        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def init_rclpy(name: str, args=None) -> bool:
    """``rclpy.init`` without rclpy's signal handlers; False (one error line) if rcl
    refuses the arguments (e.g. ``-p output_dir:=`` or an unreadable params file)."""
    import sys

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if args is None else list(args)
    for before, token in zip(argv, argv[1:]):
        if before in ('-p', '--param') and token.endswith(':=') and token.count(':=') == 1:
            # rcl's refusal is two lines without the reason; say it in one
            print(f"{name}: parameter '{token[:-2]}' has no value (for an empty string "
                  f"write -p \"{token}''\")", file=sys.stderr)
            return False
        if before == '--params-file' and not Path(token).is_file():     # a FIFO would block rcl
            kind = 'no such file' if not Path(token).exists() else 'not a regular file'
            print(f'{name}: params file {token}: {kind}', file=sys.stderr)
            return False
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:         # RCLError
        print(f'{name}: {" ".join(str(exc).split())}', file=sys.stderr)
        return False
    return True


CLOCK_REPORT_EVERY = 100      # a refused /clock message is logged the first time and every 100th


class ClockGuard:
    """The ``/clock`` callback :func:`guard_clock` installs; ``refused`` counts the
    messages it dropped."""

    def __init__(self, node, callback):
        self._node, self._callback = node, callback
        self.refused = 0

    def __call__(self, msg) -> None:
        if msg.clock.sec < 0:
            self.refused += 1
            if self.refused == 1 or self.refused % CLOCK_REPORT_EVERY == 0:
                self._node.get_logger().warning(
                    f'/clock message at {msg.clock.sec} s {msg.clock.nanosec} ns refused '
                    f'(a negative time); {self.refused} so far, the clock keeps its last time')
            return
        self._callback(msg)


def guard_clock(node) -> ClockGuard | None:
    """Drop ``/clock`` messages that rclpy cannot turn into a time, with a warning.

    rclpy's ``TimeSource.clock_callback`` builds ``Time.from_msg(msg.clock)``, which
    raises ``ValueError`` for a negative time; the exception leaves the executor and
    ends whichever node runs on sim time (the alignment, a recorder on sim time), from
    one message of any ``/clock`` publisher.  The guard replaces that callback on the
    node's time source (the subscription it has now, and any it makes when
    ``use_sim_time`` is set later) by a :class:`ClockGuard`, which refuses such a message
    and passes the others on unchanged.  Calling it again returns the same guard; without
    rclpy's private attributes it does nothing and returns None.
    """
    source = getattr(node, '_time_source', None)
    callback = getattr(source, 'clock_callback', None)
    if callback is None or isinstance(callback, ClockGuard):
        return callback
    guard = ClockGuard(node, callback)
    source.clock_callback = guard
    subscription = getattr(source, '_clock_sub', None)
    if subscription is not None:
        subscription.callback = guard
    return guard


def spin_until_stopped(executor, stop, done=None, poll_s: float = SIGNAL_POLL_S) -> None:
    """Spin ``executor`` until the event ``stop`` is set, ``done()`` is true or the
    context is shut down."""
    while not stop.is_set() and executor.context.ok() and not (done is not None and done()):
        executor.spin_once(timeout_sec=poll_s)


def run_node(node_class, name: str, args=None, *, done=None, after_spin=None,
             errors=(ParameterError,), level: str = 'fatal', exit_status=None) -> int:
    """``main()`` of a node built from schema parameters (ros2/demos style).

    ``-h``/``--help`` prints the usage from ``node_class.SCHEMAS`` and returns 0.
    Spins ``node_class()`` (its ``/clock`` guarded: :func:`guard_clock`) until
    SIGINT/SIGTERM, shutdown or ``done(node)``, calls
    ``after_spin(executor, node)`` (e.g. to drain what the subscriptions hold), then
    closes (``node.close()`` if it has one), destroys it and shuts down: exit status 0,
    or ``exit_status(node)``, no traceback, whatever callback was in flight.  An
    exception of ``errors`` (a refused start-up parameter by default) is one log line
    at ``level`` (``'fatal'`` or ``'error'``) and exit status 1, and so is an argument
    rcl refuses (e.g. an unreadable params file).
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    if wants_help(args):
        sys.stdout.write(usage(name, node_class.USAGE, node_class.SCHEMAS))
        return 0
    with StopSignals() as signals:
        if not init_rclpy(name, args):
            return 1
        node = None
        try:
            signals.interrupting = True          # constructing: a signal ends it at once
            try:
                node = node_class()
            finally:
                signals.interrupting = False
            guard_clock(node)
            warn_unknown_parameters(node)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            spin_until_stopped(executor, signals.stop,
                               done=None if done is None else (lambda: done(node)))
            if after_spin is not None:
                after_spin(executor, node)
        except errors as exc:
            # one call site per severity (rclpy refuses two severities from one line)
            if level == 'error':
                rclpy.logging.get_logger(name).error(str(exc))
            else:
                rclpy.logging.get_logger(name).fatal(str(exc))
            return 1
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if node is not None:
                if hasattr(node, 'close'):
                    node.close()
                node.destroy_node()
            rclpy.try_shutdown()
    return exit_status(node) if exit_status is not None and node is not None else 0
