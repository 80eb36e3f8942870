"""The schema machinery: one source of names, units, defaults and validation.

Every tunable of the project is a field of a frozen dataclass (the schemas are in
:mod:`gyrocompass_ros.core.params` and, for the nodes' own options, in the node
modules).  Field metadata (built with :func:`param`) carries the unit, a one-line
description, the admissible range and whether the value may change while a node runs.
The nodes declare their ROS parameters from these fields
(``gyrocompass_ros.nodes.ros_params``), the YAML files in ``config/`` use the same names,
and the offline tools build the same objects from YAML (:func:`load_yaml`,
:meth:`Schema.from_mapping`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import field
from typing import Any, ClassVar, Mapping

import yaml


class ParameterError(ValueError):
    """A parameter value is refused; the message names the parameter."""

    def __init__(self, name: str, value: Any, reason: str):
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"parameter '{name}' = {value!r} refused: {reason}")


def param(default, unit: str, description: str, *, min=None, max=None,
          min_open=False, max_open=False, read_only=False, choices=None):
    """A schema field with its unit, description, range and mutability.

    ``min``/``max`` bound the value (closed unless ``*_open``); ``choices`` lists the
    admissible strings; ``read_only`` marks values that cannot change mid-run.
    """
    return field(default=default, metadata=dict(
        unit=unit, description=description, min=min, max=max, min_open=min_open,
        max_open=max_open, read_only=read_only, choices=choices))


def check_value(f: dataclasses.Field, value) -> None:
    """Raise ParameterError if ``value`` is outside field ``f``'s range or choices."""
    m = f.metadata
    if m.get('choices') is not None:
        if value not in m['choices']:
            raise ParameterError(f.name, value, f"must be one of {', '.join(m['choices'])}")
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ParameterError(f.name, value, 'must be finite')
    lo, hi = m.get('min'), m.get('max')
    if lo is not None and (value < lo or (m.get('min_open') and value == lo)):
        raise ParameterError(f.name, value, f"must be {'>' if m.get('min_open') else '>='} {lo}")
    if hi is not None and (value > hi or (m.get('max_open') and value == hi)):
        raise ParameterError(f.name, value, f"must be {'<' if m.get('max_open') else '<='} {hi}")


def _coerce(f: dataclasses.Field, value):
    """``value`` as the field's type, or ParameterError.

    An int is a float; a string that spells a number is one too, because YAML 1.1
    reads ``2e5`` (no decimal point) as a string.  Nothing else is converted.
    """
    kind = ({'float': float, 'int': int, 'str': str, 'bool': bool}.get(f.type, f.type)
            if isinstance(f.type, str) else f.type)
    if kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(f.name, value, 'must be true or false')
        return value
    if kind is float:
        if isinstance(value, bool):
            raise ParameterError(f.name, value, 'must be a number')
        if isinstance(value, (int, float)):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ParameterError(f.name, value, 'must be a number')
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ParameterError(f.name, value, 'must be an integer')
    if kind is str and not isinstance(value, str):
        raise ParameterError(f.name, value, 'must be a string')
    return value


class Schema:
    """Mixin for schema dataclasses: validation on construction, YAML and dict helpers."""

    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field]]   # every schema is a dataclass

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _coerce(f, getattr(self, f.name)))
            check_value(f, getattr(self, f.name))
        self.check()

    def check(self) -> None:
        """Cross-field checks; subclasses override."""

    @classmethod
    def field_map(cls) -> dict[str, dataclasses.Field]:
        return {f.name: f for f in dataclasses.fields(cls)}

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], unknown: str = 'error'):
        """Build from a mapping of parameter names to values.

        Parameters
        ----------
        values : Mapping of str to object
            Names and values; the fields not given keep their defaults.
        unknown : {'error', 'ignore'}
            What to do with a name that is not a field of ``cls``: ``'error'`` refuses it
            (ParameterError naming it: a typo must not pass silently); ``'ignore'`` drops
            it (a params file's ``/**`` section describes every node, and one schema takes
            its own names from it).  :meth:`unknown_names` lists what is dropped.

        Returns
        -------
        Schema
            The validated instance.

        Raises
        ------
        ParameterError
            An unknown name (with ``unknown='error'``) or a value out of its range.
        """
        if unknown not in ('error', 'ignore'):
            raise ValueError(f"unknown must be 'error' or 'ignore', not {unknown!r}")
        names = cls.unknown_names(values)
        if names and unknown == 'error':
            raise ParameterError(names[0], values[names[0]], f'unknown parameter for {cls.__name__}')
        known = cls.field_map()
        return cls(**{k: v for k, v in values.items() if k in known})

    @classmethod
    def unknown_names(cls, values: Mapping[str, Any]) -> list[str]:
        """The names in ``values`` that are not fields of ``cls``, sorted."""
        return sorted(set(values) - set(cls.field_map()))

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def load_yaml(path, node_name: str | None = None) -> dict[str, Any]:
    """Parameters from a ROS 2 params file (``node: {ros__parameters: {...}}``) as a flat dict.

    ``/**`` applies to every node; a section named ``node_name`` overrides it.  A flat
    mapping (no ``ros__parameters``) is accepted too.
    """
    with open(path) as fh:
        doc = yaml.safe_load(fh) or {}
    if not any(isinstance(v, dict) and 'ros__parameters' in v for v in doc.values()):
        return dict(doc)
    merged: dict[str, Any] = {}
    for key in ('/**', node_name):
        section = doc.get(key) if key else None
        if section:
            merged.update(section.get('ros__parameters', {}))
    return merged
