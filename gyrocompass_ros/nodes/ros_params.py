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
* :func:`read_schema` builds the dataclass from the node's current values;
* :func:`apply_parameters_set` is what a node does with values set at runtime (its options at
  once, the estimator's at the next restart), :func:`retimed` a timer at a period set so;
* :func:`usage` is a node's ``--help`` text from its schemas;
* :func:`warn_unknown_parameters` names the parameters given that no node has
  (:data:`~gyrocompass_ros.nodes.options.NODE_SCHEMAS`: no node module is imported here).

Running a node (signals, ``rclpy.init``, the spin loop) is ``nodes.lifecycle``'s.

Example
-------
>>> params = declare_schema(node, PlatformParams)          # doctest: +SKIP
>>> later = read_schema(node, PlatformParams)              # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
from typing import Callable, TypeVar

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from gyrocompass_ros.core.schema import ParameterError, check_value
from gyrocompass_ros.nodes.options import NODE_SCHEMAS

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


def apply_parameters_set(node: Node, parameters: list[Parameter], options: type, deferred: tuple,
                         apply: Callable[[object], None]) -> None:
    """What a node does with parameters set at runtime (an ``add_post_set_parameters_callback``):
    its own options (schema ``options``) are read again and handed to ``apply`` at once; the
    parameters of the ``deferred`` schemas (the estimator's) take effect at the next restart,
    which one info line says."""
    if any(p.name in options.field_map() for p in parameters):
        apply(read_schema(node, options))
    names = {f.name for schema in deferred for f in dataclasses.fields(schema)}
    changed = [p for p in parameters if p.name in names]
    if changed:
        node.get_logger().info(', '.join(f'{p.name} = {p.value}' for p in changed)
                               + ' take effect at the next restart')


def retimed(node: Node, timer, period_s: float, callback):
    """``timer`` at ``period_s``: itself when its period is that already, else a new timer on the
    node's clock with ``callback`` (the old one destroyed)."""
    if timer.timer_period_ns == int(round(period_s * 1e9)):
        return timer
    node.destroy_timer(timer)
    return node.create_timer(period_s, callback)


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


# ---------------------------------------------------------------------------- unknown keys
STANDARD_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})
STANDARD_PREFIXES = ('qos_overrides.',)


def known_parameters() -> frozenset[str]:
    """Every parameter name of every gyrocompass_ros node (a ``/**`` section serves them all)."""
    names = set(STANDARD_PARAMETERS)
    for schemas in NODE_SCHEMAS.values():
        for schema in schemas:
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
