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
  ``Poly`` (``NDArray``)                **string** read by :func:`gpc_ros.core.poly.parse_poly`:
  thesis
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
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from gpc_ros.core.settings import (
    FieldSpec,
    field_specs,
    from_param,
    poly_to_text,
    replace_paths,
    to_param,
)

__all__ = ['ConfigParameters', 'FieldSpec', 'poly_to_text', 'ros_type']

ConfigT = TypeVar('ConfigT')

MAX_POLY_TERMS = 64
"""Polynomial parameters take at most this many coefficients (thesis models have fewer than
10). Checked before the text is parsed and validated: ``(1-0.5q^-1)^1000000`` would keep the
parser busy for minutes, and the root checks of a config cost O(n^3) in the degree, so an
unbounded polynomial set over the parameter service would stall the node (and the lock step)."""

_EXPONENT = re.compile(r'\^\s*[-+]?\s*(\d+)')

_POLY_HINT = 'polynomial in q^-1: thesis notation such as (1-0.8q^-1)^2 or coefficients 1, -0.8'

_KIND_TYPES: Mapping[str, Parameter.Type] = {
    'bool': Parameter.Type.BOOL,
    'int': Parameter.Type.INTEGER,
    'float': Parameter.Type.DOUBLE,
    'str': Parameter.Type.STRING,
    'enum': Parameter.Type.STRING,
    'poly': Parameter.Type.STRING,
    'poly_tuple': Parameter.Type.STRING,
    'floats': Parameter.Type.DOUBLE_ARRAY,
    'ints': Parameter.Type.INTEGER_ARRAY,
    'strs': Parameter.Type.STRING_ARRAY,
    'bools': Parameter.Type.BOOL_ARRAY,
}


def ros_type(spec: FieldSpec) -> Parameter.Type:
    """The ROS parameter type of a field."""
    return _KIND_TYPES[spec.kind]


def _descriptor(spec: FieldSpec) -> ParameterDescriptor:
    metadata = spec.metadata
    doc = str(metadata.get('doc', metadata.get('description', '')))
    if spec.kind in ('poly', 'poly_tuple'):
        doc = f'{doc} ({_POLY_HINT})' if doc else _POLY_HINT
    if spec.kind == 'float' and spec.optional:
        doc = f'{doc} (.nan: not set)'.strip()
    descriptor = ParameterDescriptor(
        name=spec.name,
        type=ros_type(spec).value,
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
    metadata
        Per-parameter descriptor overrides (name without ``prefix`` -> ``doc``, ``range``,
        ``read_only``), for configs whose fields carry no metadata.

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
        metadata: Mapping[str, Mapping[str, Any]] | None = None,
    ) -> None:
        if not dataclasses.is_dataclass(default) or isinstance(default, type):
            msg = f'ConfigParameters needs a dataclass instance, got {default!r}'
            raise TypeError(msg)
        self._node = node
        self._on_change = on_change
        self._validate = validate
        self.specs, self.skipped = field_specs(default, prefix=prefix, metadata=metadata)
        startup: dict[tuple[str, ...], Any] = {}
        for spec in self.specs.values():
            startup[spec.path] = _convert(spec, self._declare(spec, default))
        try:
            candidate = replace_paths(default, startup)
        except TypeError as exc:
            msg = f'{type(default).__name__}: {exc}'
            raise ValueError(msg) from None
        self._config: ConfigT = self._checked(candidate)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def _declare(self, spec: FieldSpec, default: Any) -> Any:
        """Declare one parameter; return its start-up value (default or override)."""
        descriptor = _descriptor(spec)
        value = to_param(spec, _get(default, spec.path))
        if value != []:
            return self._node.declare_parameter(spec.name, value, descriptor).value
        # An empty list would be typed BYTE_ARRAY: declare by type, then set the empty default
        # before the descriptor (possibly read-only) is applied.
        writable = ParameterDescriptor(name=spec.name, description=descriptor.description)
        declared = self._node.declare_parameter(spec.name, ros_type(spec), writable)
        if declared.type_ == Parameter.Type.NOT_SET:
            self._node.set_parameters([Parameter(spec.name, ros_type(spec), [])])
        self._node.set_descriptor(spec.name, descriptor)
        return self._node.get_parameter(spec.name).value

    @property
    def config(self) -> ConfigT:
        """The current, validated config."""
        return self._config

    def _checked(self, candidate: ConfigT) -> ConfigT:
        if self._validate is not None:
            self._validate(candidate)
        return candidate

    def _changes(self, parameters: Sequence[Parameter]) -> dict[tuple[str, ...], Any]:
        changes: dict[tuple[str, ...], Any] = {}
        for parameter in parameters:
            spec = self.specs.get(parameter.name)
            if spec is not None and parameter.type_ != Parameter.Type.NOT_SET:
                changes[spec.path] = _convert(spec, parameter.value)
        return changes

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            changes = self._changes(parameters)
            if changes:
                self._checked(replace_paths(self._config, changes))
        except (ValueError, TypeError) as exc:
            return SetParametersResult(
                successful=False,
                reason=_naming([p.name for p in parameters if p.name in self.specs], str(exc)),
            )
        return SetParametersResult(successful=True)

    def _post_set(self, parameters: list[Parameter]) -> None:
        changes = self._changes(parameters)
        if not changes:
            return
        self._config = replace_paths(self._config, changes)
        if self._on_change is not None:
            self._on_change(self._config)


def _naming(names: Sequence[str], reason: str) -> str:
    """The reason of a rejection, prefixed with the parameter names it does not mention (a
    nested field's own message names the field, ``u_min``, not the parameter,
    ``limits.u_min``)."""
    if not names or any(name in reason for name in names):
        return reason
    return f'{", ".join(names)}: {reason}'


def _poly_value(spec: FieldSpec, value: Any) -> Any:
    """``from_param`` for a polynomial parameter, with the :data:`MAX_POLY_TERMS` bound."""
    name = spec.name
    if isinstance(value, list | tuple):
        if len(value) > MAX_POLY_TERMS:
            msg = f'{name}: at most {MAX_POLY_TERMS} coefficients, got {len(value)}'
            raise ValueError(msg)
    else:
        text = str(value)
        big = [int(e) for e in _EXPONENT.findall(text) if int(e) >= MAX_POLY_TERMS]
        if big or len(text) > 40 * MAX_POLY_TERMS:
            what = f'a power {big[0]}' if big else f'{len(text)} characters'
            msg = f'{name}: at most {MAX_POLY_TERMS} coefficients, got {what} in {text[:60]!r}'
            raise ValueError(msg)
    poly = from_param(spec, value)
    if poly is not None and len(poly) > MAX_POLY_TERMS:
        msg = f'{name}: at most {MAX_POLY_TERMS} coefficients, got {len(poly)}'
        raise ValueError(msg)
    return poly


def _convert(spec: FieldSpec, value: Any) -> Any:
    """Parameter value -> field value (``from_param``, polynomials bounded)."""
    if spec.kind in ('poly', 'poly_tuple'):
        return _poly_value(spec, value)
    return from_param(spec, value)


def _get(config: Any, path: tuple[str, ...]) -> Any:
    for name in path:
        config = getattr(config, name)
    return config
