"""Parameter values <-> config field values: the one conversion, shared by ROS and in-process.

A frozen dataclass config (``GPCConfig``, ``EstimatorConfig``, a plant config, ...) is exposed as
flat, dotted parameter names (nested dataclasses: ``limits.u_max``) whose values are plain
ROS-parameter values (bool, int, float, str, lists of those). :class:`FieldSpec` says how one
field maps to one parameter:

====================================  ===========================================================
field                                 parameter value
====================================  ===========================================================
``bool`` / ``int`` / ``str``          the same type (an ``enum.Enum`` or ``Literal`` as text)
``float`` (also an int default)       float; ``float | None``: ``.nan`` means None
``Poly`` (``NDArray``)                **text** read by :func:`gpc_ros.core.poly.parse_poly` (thesis
                                      notation ``'(1-0.8q^-1)^2'`` or ``'1, -0.8'``); written as
                                      the exact coefficient list. ``Poly | None``: ``''`` is None
``EstimatorConfig.C_e``               also polynomial text (the field is ``Sequence[float]``: the
                                      one special case, see :data:`POLY_SEQUENCE_FIELDS`)
``tuple[float|int|str|bool, ...]``    a list of that type (converted back to a tuple)
====================================  ===========================================================

Fields declared ``init=False``, marked ``metadata={'ros': False}``, or of any other type (a
None default without a sentinel, a tuple of dataclasses) are not parameters (``skipped``).

This module does not import rclpy: :mod:`gpc_ros.scenario.stack` builds the in-process loop with it
and
:mod:`gpc_ros.nodes.params` declares the ROS parameters with it, so both build identical cores.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from gpc_ros.core.poly import parse_poly

__all__ = [
    'POLY_SEQUENCE_FIELDS',
    'FieldSpec',
    'apply_values',
    'current_values',
    'field_docs',
    'field_specs',
    'from_param',
    'parse_event',
    'poly_to_text',
    'to_param',
]

POLY_SEQUENCE_FIELDS: Mapping[str, frozenset[str]] = {'EstimatorConfig': frozenset({'C_e'})}
"""``Sequence[float]`` fields that are polynomials and so are written as polynomial text."""

ARRAY_KINDS = ('floats', 'ints', 'strs', 'bools')
_CASTS: Mapping[str, type] = {'floats': float, 'ints': int, 'strs': str, 'bools': bool}


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """How one config field maps to one parameter.

    ``kind`` is one of ``bool int float str enum poly poly_tuple floats ints strs bools``;
    ``metadata`` holds ``doc``, ``range`` and ``read_only`` when given.
    """

    name: str
    path: tuple[str, ...]
    kind: str
    optional: bool
    template: Any
    metadata: Mapping[str, Any]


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


def _kind_of(annotation: str, value: Any) -> str | None:
    """The parameter kind of a field, or None when it cannot be a parameter."""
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


def field_docs(cls: type) -> dict[str, str]:
    """Descriptions of the fields from a numpydoc ``Parameters``/``Attributes`` section.

    An entry ``name`` or ``a, b`` at the section indentation, followed by indented text.
    """
    doc = cls.__doc__ or ''
    docs: dict[str, str] = {}
    lines = doc.expandtabs().splitlines()
    in_section = False
    names: list[str] = []
    indent = 0
    text: list[str] = []

    def flush() -> None:
        if names and text:
            for n in names:
                docs.setdefault(n, ' '.join(text))

    for i, line in enumerate(lines):
        stripped = line.strip()
        underline = i + 1 < len(lines) and set(lines[i + 1].strip()) == {'-'}
        if underline and stripped:
            flush()
            names, text = [], []
            in_section = stripped in ('Parameters', 'Attributes')
            indent = len(line) - len(line.lstrip())
            continue
        if not in_section or not stripped or set(stripped) == {'-'}:
            continue
        if len(line) - len(line.lstrip()) == indent:
            flush()
            names = [n.strip() for n in stripped.split(',') if n.strip()]
            text = []
        else:
            text.append(stripped)
    flush()
    return docs


def field_specs(
    config: Any,
    *,
    prefix: str = '',
    metadata: Mapping[str, Mapping[str, Any]] | None = None,
) -> tuple[dict[str, FieldSpec], list[str]]:
    """The parameters of a dataclass config instance: ``(specs by name, skipped names)``.

    ``metadata`` (by parameter name, without ``prefix``) is merged over the fields' own
    ``field(metadata=...)``; descriptions default to the class docstring (:func:`field_docs`).
    """
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        msg = f'config: expected a dataclass instance, got {config!r}'
        raise TypeError(msg)
    specs: dict[str, FieldSpec] = {}
    skipped: list[str] = []
    _collect(config, prefix, '', (), dict(metadata or {}), specs, skipped)
    return specs, skipped


def _collect(  # noqa: PLR0917  (a private recursive helper)
    config: Any,
    prefix: str,
    dotted: str,
    path: tuple[str, ...],
    extra: Mapping[str, Mapping[str, Any]],
    specs: dict[str, FieldSpec],
    skipped: list[str],
) -> None:
    cls = type(config)
    docs = field_docs(cls)
    poly_sequences = POLY_SEQUENCE_FIELDS.get(cls.__name__, frozenset())
    for f in dataclasses.fields(config):
        if not f.init or f.metadata.get('ros', True) is False:
            continue
        value = getattr(config, f.name)
        local = dotted + f.name
        name = prefix + local
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            _collect(value, prefix, local + '.', (*path, f.name), extra, specs, skipped)
            continue
        annotation = _annotation(f)
        kind = 'poly_tuple' if f.name in poly_sequences else _kind_of(annotation, value)
        optional = 'None' in annotation
        if kind is None or (value is None and kind not in ('poly', 'poly_tuple', 'float')):
            skipped.append(name)
            continue
        meta: dict[str, Any] = {}
        if f.name in docs:
            meta['doc'] = docs[f.name]
        meta.update(f.metadata)
        meta.update(extra.get(local, {}))
        specs[name] = FieldSpec(name, (*path, f.name), kind, optional, value, meta)


def to_param(spec: FieldSpec, value: Any) -> Any:
    """Field value -> parameter value."""
    if spec.kind in ('poly', 'poly_tuple'):
        return '' if value is None else poly_to_text(value)
    if spec.kind == 'float':
        return math.nan if value is None else float(value)
    if spec.kind == 'enum':
        return str(value.value)
    if spec.kind in ARRAY_KINDS:
        cast = _CASTS[spec.kind]
        return [cast(v) for v in value]
    return value


def check_param_type(spec: FieldSpec, value: Any) -> None:
    """Raise ``ValueError`` for a value rclpy would reject for this parameter's type.

    The default value fixes a ROS parameter's type: an int for a double parameter, a number for
    a string parameter or a mixed list are rejected at start-up.
    """
    ok: bool
    if spec.kind == 'bool':
        ok = isinstance(value, bool)
    elif spec.kind == 'int':
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif spec.kind == 'float':
        ok = isinstance(value, float)
    elif spec.kind in ('str', 'enum', 'poly', 'poly_tuple'):
        ok = isinstance(value, str)
    else:
        cast = _CASTS[spec.kind]
        ok = isinstance(value, list | tuple) and all(
            type(v) is cast
            for v in value  # exact type: bool is an int subclass
        )
    if not ok:
        msg = (
            f'{spec.name}: a {spec.kind} parameter, got {value!r} ({type(value).__name__}); '
            'write doubles with a decimal point (3.0) and polynomials as text'
        )
        raise ValueError(msg)


def from_param(spec: FieldSpec, value: Any) -> Any:
    """Parameter value -> field value; raises ``ValueError`` for text that does not parse."""
    if spec.kind in ('poly', 'poly_tuple'):
        if spec.optional and (value is None or not str(value).strip()):
            return None
        if isinstance(value, list | tuple):
            poly = parse_poly([float(v) for v in value], name=spec.name)
        else:
            poly = parse_poly(str(value), name=spec.name)
        return tuple(float(c) for c in poly) if spec.kind == 'poly_tuple' else poly
    if spec.kind == 'float':
        if isinstance(value, bool) or not isinstance(value, int | float):
            msg = f'{spec.name}: must be a number, got {value!r}'
            raise ValueError(msg)
        return None if spec.optional and math.isnan(value) else float(value)
    if spec.kind == 'enum':
        try:
            return type(spec.template)(value)
        except ValueError:
            allowed = ', '.join(str(m.value) for m in type(spec.template))
            msg = f'{spec.name}: must be one of {allowed}, got {value!r}'
            raise ValueError(msg) from None
    if spec.kind in ARRAY_KINDS:
        items = [] if value is None else list(value)
        converted = [_CASTS[spec.kind](v) for v in items]
        return converted if isinstance(spec.template, list) else tuple(converted)
    return value


def replace_paths(config: Any, changes: Mapping[tuple[str, ...], Any]) -> Any:
    """``dataclasses.replace`` along field paths (nested configs are replaced bottom-up)."""
    direct: dict[str, Any] = {}
    nested: dict[str, dict[tuple[str, ...], Any]] = {}
    for path, value in changes.items():
        if len(path) == 1:
            direct[path[0]] = value
        else:
            nested.setdefault(path[0], {})[path[1:]] = value
    for head, sub in nested.items():
        direct[head] = replace_paths(getattr(config, head), sub)
    return dataclasses.replace(config, **direct) if direct else config


def apply_values(
    config: Any,
    values: Mapping[str, Any],
    *,
    strict: bool = False,
    ignore_unknown: bool = False,
) -> Any:
    """A new config with parameter values (dotted names) applied and validated.

    Parameters
    ----------
    config
        The current config (a dataclass instance).
    values
        Parameter name -> parameter value (as in a params file or a ROS parameter).
    strict
        Also check the value types as rclpy would (:func:`check_param_type`).
    ignore_unknown
        Skip names that are not parameters of ``config`` (else ``ValueError``).

    Raises
    ------
    ValueError
        Naming the parameter and the value, from the conversion or from the config's
        ``__post_init__``.
    """
    specs, _ = field_specs(config)
    changes: dict[tuple[str, ...], Any] = {}
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            if ignore_unknown:
                continue
            msg = (
                f'{name}: not a parameter of {type(config).__name__} (parameters: {sorted(specs)})'
            )
            raise ValueError(msg)
        if strict:
            check_param_type(spec, value)
        if spec.kind in ('float',) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        changes[spec.path] = from_param(spec, value)
    try:
        return replace_paths(config, changes) if changes else config
    except TypeError as exc:
        msg = f'{type(config).__name__}: {exc}'
        raise ValueError(msg) from None


def current_values(config: Any) -> dict[str, Any]:
    """Every parameter of a config with its current value (parameter form)."""
    specs, _ = field_specs(config)
    out: dict[str, Any] = {}
    for name, spec in specs.items():
        value = config
        for part in spec.path:
            value = getattr(value, part)
        out[name] = to_param(spec, value)
    return out


_EVENT = re.compile(r'^\s*(\S+)\s+(\S+)\s+(\S+)\s+(.+?)\s*$')


def parse_event(text: str) -> tuple[float, str, str, Any]:
    """``'750.0 plant inlet_flow_cm3_s 66.0'`` -> ``(750.0, 'plant', 'inlet_flow_cm3_s', 66.0)``.

    The value is read as YAML (``66.0``, ``true``, ``'(1-0.9q^-1)'``, ``[1.0, 2.0]``).

    Raises
    ------
    ValueError
        If the text is not ``TIME_S NODE PARAM VALUE`` with a finite time >= 0.
    """
    match = _EVENT.match(text)
    if match is None:
        msg = f"events: expected 'TIME_S NODE PARAM VALUE', got {text!r}"
        raise ValueError(msg)
    time_text, node, param, value_text = match.groups()
    try:
        time_s = float(time_text)
    except ValueError:
        time_s = math.nan
    if not (math.isfinite(time_s) and time_s >= 0.0):
        msg = f'events: TIME_S must be a finite number >= 0, got {time_text!r} in {text!r}'
        raise ValueError(msg)
    try:
        value = yaml.safe_load(value_text)
    except yaml.YAMLError:
        value = value_text
    return time_s, node.strip('/'), param, value
