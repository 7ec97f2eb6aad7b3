# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Declare ROS parameters from a frozen dataclass config, validate and retune through it.

One :class:`ConfigParameters` object owns the parameters of one config dataclass on one node:

* every field becomes one parameter, nested dataclass fields become dotted names
  (``limits.u_max``), optionally under a ``prefix`` (``'lockstep.'``);
* the ROS type follows the field (annotation first, then the default value):

  ====================================  ===========================================================
  field                                 ROS parameter
  ====================================  ===========================================================
  ``bool``                              bool
  ``int``                               integer
  ``float`` (also an int default)       double (the default is declared as float, so ``3`` in YAML
                                        is rejected by rclpy: write ``3.0``)
  ``float | None``                      double; ``.nan`` means None
  ``str``, ``enum.Enum``                string (an enum by its value)
  ``Poly`` (``NDArray``)                **string** read by :func:`gpc_ros.poly.parse_poly`: thesis
                                        notation (``'(1-0.8q^-1)^2'``) or a coefficient list
                                        (``'1, -0.8'``: q^0, q^-1, ...); declared as the exact
                                        coefficient list. ``Poly | None``: ``''`` means None
  ``tuple[float|int|str|bool, ...]``    double / integer / string / bool array
  ====================================  ===========================================================

  Other fields (or a None default without a sentinel) are not declared; see ``skipped``.
* ``field(metadata=...)`` keys read: ``'doc'`` (description), ``'range'`` (``(lo, hi)`` or
  ``(lo, hi, step)``; floating_point_range or integer_range), ``'read_only'`` (structural
  parameters: model orders, sample time, topic names), ``'ros'`` (False: do not declare).
* an on-set callback converts the changed values, builds ``dataclasses.replace(config, ...)``
  (the dataclass ``__post_init__`` raises ``ValueError`` naming the field and value) and rejects
  with that message; names it does not own are accepted (rclpy: never reject foreign names);
* a post-set callback stores the new config and calls ``on_change(new_config)``; the node then
  calls ``core.retune(new_config)``, which takes effect from the next sample without a reset.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from gpc_ros.poly import parse_poly

ConfigT = TypeVar('ConfigT')

_POLY_HINT = 'polynomial in q^-1: thesis notation such as (1-0.8q^-1)^2 or coefficients 1, -0.8'


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """How one config field maps to one ROS parameter."""

    name: str
    path: tuple[str, ...]
    kind: str
    ros_type: Parameter.Type
    optional: bool
    template: Any


def poly_to_text(coefficients: Any) -> str:
    """Render coefficients as the exact list text ``'1.0, -0.8'`` (round-trips bit for bit)."""
    return ', '.join(repr(float(c)) for c in np.asarray(coefficients, dtype=float).ravel())


def _annotation(f: dataclasses.Field[Any]) -> str:
    return f.type if isinstance(f.type, str) else repr(f.type)


def _array_kind(annotation: str, value: Sequence[Any]) -> str | None:
    items = list(value)
    for kind, typ in (('bools', bool), ('ints', int), ('floats', float), ('strs', str)):
        if items and all(
            isinstance(v, typ) and not (typ is int and isinstance(v, bool)) for v in items
        ):
            return 'floats' if kind == 'ints' and 'float' in annotation else kind
    if not items:
        for kind, word in (
            ('floats', 'float'),
            ('ints', 'int'),
            ('strs', 'str'),
            ('bools', 'bool'),
        ):
            if word in annotation:
                return kind
    return None


_KIND_TYPES: Mapping[str, Parameter.Type] = {
    'bool': Parameter.Type.BOOL,
    'int': Parameter.Type.INTEGER,
    'float': Parameter.Type.DOUBLE,
    'str': Parameter.Type.STRING,
    'enum': Parameter.Type.STRING,
    'poly': Parameter.Type.STRING,
    'floats': Parameter.Type.DOUBLE_ARRAY,
    'ints': Parameter.Type.INTEGER_ARRAY,
    'strs': Parameter.Type.STRING_ARRAY,
    'bools': Parameter.Type.BOOL_ARRAY,
}


def _kind_of(annotation: str, value: Any) -> str | None:
    """Return the parameter kind of a field, or None when it cannot be a parameter."""
    first = annotation.split('|', maxsplit=1)[0].strip()
    if 'Poly' in annotation or 'NDArray' in annotation or isinstance(value, np.ndarray):
        return 'poly'
    if isinstance(value, bool) or first == 'bool':
        return 'bool' if isinstance(value, bool) else None
    if first == 'float' and (value is None or isinstance(value, int | float)):
        return 'float'
    if isinstance(value, int):
        return 'int'
    if isinstance(value, enum.Enum):
        return 'enum'
    if isinstance(value, str):
        return 'str'
    if isinstance(value, tuple | list):
        return _array_kind(annotation, value)
    return None


def _to_ros(spec: ParamSpec, value: Any) -> Any:
    """Field value -> ROS parameter value."""
    if spec.kind == 'poly':
        return '' if value is None else poly_to_text(value)
    if spec.kind == 'float':
        return math.nan if value is None else float(value)
    if spec.kind == 'enum':
        return str(value.value)
    if spec.kind in ('floats', 'ints', 'strs', 'bools'):
        cast = {'floats': float, 'ints': int, 'strs': str, 'bools': bool}[spec.kind]
        return [cast(v) for v in value]
    return value


def _from_ros(spec: ParamSpec, value: Any) -> Any:
    """ROS parameter value -> field value; raises ValueError for text that does not parse."""
    if spec.kind == 'poly':
        if spec.optional and (value is None or not str(value).strip()):
            return None
        return parse_poly(str(value), name=spec.name)
    if spec.kind == 'float':
        return None if spec.optional and math.isnan(value) else float(value)
    if spec.kind == 'enum':
        try:
            return type(spec.template)(value)
        except ValueError:
            allowed = ', '.join(str(m.value) for m in type(spec.template))
            msg = f'{spec.name}: must be one of {allowed}, got {value!r}'
            raise ValueError(msg) from None
    if spec.kind in ('floats', 'ints', 'strs', 'bools'):
        items = [] if value is None else list(value)
        cast = {'floats': float, 'ints': int, 'strs': str, 'bools': bool}[spec.kind]
        converted = [cast(v) for v in items]
        return converted if isinstance(spec.template, list) else tuple(converted)
    return value


def _descriptor(spec: ParamSpec, metadata: Mapping[str, Any]) -> ParameterDescriptor:
    doc = str(metadata.get('doc', metadata.get('description', '')))
    if spec.kind == 'poly':
        doc = f'{doc} ({_POLY_HINT})' if doc else _POLY_HINT
    if spec.kind == 'float' and spec.optional:
        doc = f'{doc} (.nan: not set)'.strip()
    descriptor = ParameterDescriptor(
        name=spec.name,
        type=spec.ros_type.value,
        description=doc,
        read_only=bool(metadata.get('read_only', False)),
    )
    bounds = metadata.get('range')
    if bounds is not None:
        lo, hi, *rest = bounds
        step = rest[0] if rest else 0
        if spec.kind == 'int':
            descriptor.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=int(step))]
        elif spec.kind == 'float':
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=float(step))
            ]
    return descriptor


def _apply(config: Any, changes: Mapping[tuple[str, ...], Any]) -> Any:
    """``dataclasses.replace`` along dotted paths (nested configs are replaced bottom-up)."""
    direct: dict[str, Any] = {}
    nested: dict[str, dict[tuple[str, ...], Any]] = {}
    for path, value in changes.items():
        if len(path) == 1:
            direct[path[0]] = value
        else:
            nested.setdefault(path[0], {})[path[1:]] = value
    for head, sub in nested.items():
        direct[head] = _apply(getattr(config, head), sub)
    return dataclasses.replace(config, **direct) if direct else config


class ConfigParameters(Generic[ConfigT]):
    """The ROS parameters of one frozen dataclass config on one node.

    Parameters
    ----------
    node
        The node that declares the parameters.
    default
        The default config; its field values are the parameter defaults.
    prefix
        Prepended to every parameter name, for example ``'lockstep.'``.
    on_change
        Called with the new, validated config after an accepted change.
    validate
        Optional extra check of a candidate config; raise ``ValueError`` to reject.

    Raises
    ------
    ValueError
        If the values given at start-up (``-p``, ``--params-file``) do not make a valid config.
    """

    def __init__(
        self,
        node: Node,
        default: ConfigT,
        *,
        prefix: str = '',
        on_change: Callable[[ConfigT], None] | None = None,
        validate: Callable[[ConfigT], None] | None = None,
    ) -> None:
        if not dataclasses.is_dataclass(default) or isinstance(default, type):
            msg = f'ConfigParameters needs a dataclass instance, got {default!r}'
            raise TypeError(msg)
        self._node = node
        self._on_change = on_change
        self._validate = validate
        self.specs: dict[str, ParamSpec] = {}
        self.skipped: list[str] = []
        metadata: dict[str, Mapping[str, Any]] = {}
        self._collect(default, prefix, (), metadata)
        startup: dict[tuple[str, ...], Any] = {}
        for spec in self.specs.values():
            startup[spec.path] = _from_ros(spec, self._declare(spec, default, metadata[spec.name]))
        self._config: ConfigT = self._checked(_apply(default, startup))
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def _declare(self, spec: ParamSpec, default: Any, descriptor: ParameterDescriptor) -> Any:
        """Declare one parameter; return its start-up value (default or override)."""
        value = _to_ros(spec, _get(default, spec.path))
        if value != []:
            return self._node.declare_parameter(spec.name, value, descriptor).value
        # An empty list would be typed BYTE_ARRAY: declare by type, then set the empty default
        # before the descriptor (possibly read-only) is applied.
        writable = ParameterDescriptor(name=spec.name, description=descriptor.description)
        declared = self._node.declare_parameter(spec.name, spec.ros_type, writable)
        if declared.type_ == Parameter.Type.NOT_SET:
            self._node.set_parameters([Parameter(spec.name, spec.ros_type, [])])
        self._node.set_descriptor(spec.name, descriptor)
        return self._node.get_parameter(spec.name).value

    @property
    def config(self) -> ConfigT:
        """The current, validated config."""
        return self._config

    def _collect(
        self,
        config: Any,
        prefix: str,
        path: tuple[str, ...],
        metadata: dict[str, Mapping[str, Any]],
    ) -> None:
        for f in dataclasses.fields(config):
            value = getattr(config, f.name)
            name = prefix + f.name
            if f.metadata.get('ros', True) is False:
                continue
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                self._collect(value, name + '.', (*path, f.name), metadata)
                continue
            annotation = _annotation(f)
            kind = _kind_of(annotation, value)
            optional = 'None' in annotation
            if kind is None or (value is None and kind not in ('poly', 'float')):
                self.skipped.append(name)
                continue
            spec = ParamSpec(name, (*path, f.name), kind, _KIND_TYPES[kind], optional, value)
            self.specs[name] = spec
            metadata[name] = _descriptor(spec, f.metadata)

    def _checked(self, candidate: ConfigT) -> ConfigT:
        if self._validate is not None:
            self._validate(candidate)
        return candidate

    def _changes(self, parameters: Sequence[Parameter]) -> dict[tuple[str, ...], Any]:
        changes: dict[tuple[str, ...], Any] = {}
        for parameter in parameters:
            spec = self.specs.get(parameter.name)
            if spec is not None and parameter.type_ != Parameter.Type.NOT_SET:
                changes[spec.path] = _from_ros(spec, parameter.value)
        return changes

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            changes = self._changes(parameters)
            if changes:
                self._checked(_apply(self._config, changes))
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, parameters: list[Parameter]) -> None:
        changes = self._changes(parameters)
        if not changes:
            return
        self._config = _apply(self._config, changes)
        if self._on_change is not None:
            self._on_change(self._config)


def _get(config: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        config = getattr(config, name)
    return config
