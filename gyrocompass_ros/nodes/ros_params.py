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
from typing import Callable, TypeVar

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from gyrocompass_ros.core.params import ParameterError, check_value

S = TypeVar('S')


def _is_float(f: dataclasses.Field) -> bool:
    return f.type in ('float', float)


def _default(f: dataclasses.Field):
    """The field's default with the type ROS must see (``1`` of a float field is ``1.0``)."""
    return float(f.default) if _is_float(f) else f.default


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
        type=Parameter.Type.from_parameter_value(_default(f)).value,
        description=f"{m.get('description', '')} [{unit}]" if unit else m.get('description', ''),
        additional_constraints=_constraints(m),
        read_only=bool(m.get('read_only')),
    )
    lo, hi = m.get('min'), m.get('max')
    if lo is not None and hi is not None and m.get('choices') is None:
        if _is_float(f):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo), to_value=float(hi), step=0.0)]
        elif f.type in ('int', int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
    return desc


def read_schema(node: Node, schema: type[S]) -> S:
    """Build ``schema`` from the current values of its parameters on ``node``."""
    return schema(**{f.name: node.get_parameter(f.name).value
                     for f in dataclasses.fields(schema)})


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
            node.declare_parameter(f.name, _default(f), descriptor(f))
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


def run_node(node_class, name: str, args=None) -> int:
    """``main()`` of a node built from schema parameters (ros2/demos style).

    Spins ``node_class()`` until shutdown; a refused start-up parameter is one error
    line and exit status 1, and so is an argument rcl refuses (e.g. an unreadable
    params file).
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        rclpy.init(args=args)
    except RuntimeError as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        return 1
    node = None
    try:
        node = node_class()
        rclpy.spin(node)
    except ParameterError as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
