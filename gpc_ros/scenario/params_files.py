"""Params files and their validation: reading a ROS 2 params file into one flat section per
node, splitting a section into config fields and node-level names, rejecting unknown names,
and the lossless coercion of YAML values to parameter values (the plant, node and controller
type names a params file may give are here too).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from gpc_ros.control.gpc import GPCConfig
from gpc_ros.control.gpc_controller import GPCController
from gpc_ros.control.pid import PIDConfig, PIDController
from gpc_ros.control.pole_placement import PPConfig, PPController
from gpc_ros.core.settings import apply_values, field_specs
from gpc_ros.supervision.screen import MeasurementConfig

__all__ = ['CONTROLLER_TYPES', 'NODE_NAMES', 'PLANT_NAMES', 'load_params_file', 'split_values']

PLANT_NAMES = ('A', 'B', 'C', 'D', 'E', 'F', 'C_time_varying', 'stirred_tank', 'tanks')
NODE_NAMES = ('plant', 'estimator', 'controller', 'supervisor', 'scenario')
SHARED_NAMES = frozenset({'sample_time_s', 'use_sim_time'})
"""Names a ``/**`` section may give to every node; nodes without them ignore them."""

CONTROLLER_TYPES: Mapping[str, tuple[Any, type]] = {
    'gpc': (GPCConfig(), GPCController),
    'pp': (PPConfig(), PPController),
    'pid': (PIDConfig(K_c=1.0, tau_i_s=10.0), PIDController),
}
"""``controller_type`` -> (default config, controller class)."""

Params = Mapping[str, object]

_MEASUREMENT_NAMES = frozenset(field_specs(MeasurementConfig())[0])
"""The plant node's ``fault.*`` and ``screen.*`` parameter names."""


# ------------------------------------------------------------------------------------------
# Params files


def _flatten(tree: Mapping[str, Any], prefix: str, out: dict[str, object]) -> None:
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            _flatten(value, name + '.', out)
        else:
            out[name] = value


def load_params_file(path: str | Path) -> dict[str, dict[str, object]]:
    """A ROS 2 params file as ``{node_name: {dotted parameter name: value}}``.

    Keys ``plant``, ``/plant`` and ``/ns/plant`` name a node (the last path element is used);
    ``/**`` applies to every node: its values are merged under each named node's own values and
    kept under ``'/**'`` for nodes the file does not name.

    Raises
    ------
    ValueError
        If the file is not a mapping of nodes to ``ros__parameters`` mappings.
    """
    text = Path(path).read_text(encoding='utf-8')
    document = yaml.safe_load(text) or {}
    if not isinstance(document, Mapping):
        msg = f'{path}: a params file is a mapping of node names, got {type(document).__name__}'
        raise ValueError(msg)
    nodes: dict[str, dict[str, object]] = {}
    shared: dict[str, object] = {}
    for key, section in document.items():
        if not isinstance(section, Mapping) or not isinstance(
            section.get('ros__parameters', {}), Mapping
        ):
            msg = f'{path}: {key}: expected {{ros__parameters: {{...}}}}, got {section!r}'
            raise ValueError(msg)
        flat: dict[str, object] = {}
        _flatten(section.get('ros__parameters') or {}, '', flat)
        name = str(key)
        if name in ('/**', '**'):
            shared.update(flat)
        else:
            nodes.setdefault(name.rstrip('/').rsplit('/', 1)[-1], {}).update(flat)
    result = {name: {**shared, **values} for name, values in nodes.items()}
    if shared:
        result['/**'] = dict(shared)
    return result


def _section(params: Mapping[str, Params], node: str) -> dict[str, object]:
    return {**params.get('/**', {}), **params.get(node, {})}


def split_values(
    values: Params, names: frozenset[str] | set[str], *, node: str
) -> tuple[dict[str, object], dict[str, object]]:
    """``(known, rest)``: the values whose names are in ``names`` and the others."""
    known = {k: v for k, v in values.items() if k in names}
    rest = {k: v for k, v in values.items() if k not in names}
    return known, rest


def _check_unknown(values: Params, specs: Mapping[str, Any], node: str) -> None:
    unknown = sorted(k for k in values if k not in specs and k not in SHARED_NAMES)
    # Node-level run settings (the plant's lock step and restart journal, the controller's
    # timer) are not config fields: the nodes declare them themselves.
    unknown = [
        k for k in unknown if not k.startswith(('lockstep.', 'timing.', 'restart.', 'manual.'))
    ]
    if unknown:
        msg = f'{node}: unknown parameters {unknown} (parameters: {sorted(specs)})'
        raise ValueError(msg)


def _apply(config: Any, values: Params, node: str) -> Any:
    """``apply_values`` with the rclpy type rules; unknown names are an error."""
    specs, _ = field_specs(config)
    _check_unknown(values, specs, node)
    known = {k: v for k, v in values.items() if k in specs}
    return apply_values(config, known, strict=True)


def coerce_event_values(config: Any, changes: Mapping[str, object]) -> dict[str, object]:
    """YAML event values to parameter values: an int for a double becomes a float, anything
    for a string parameter becomes its text (what the scenario node sends)."""
    specs, _ = field_specs(config)
    out: dict[str, object] = {}
    for name, value in changes.items():
        spec = specs.get(name)
        out[name] = coerce_value(spec.kind if spec else '', value)
    return out


def coerce_value(kind: str, value: object) -> object:
    """Lossless coercion of a YAML value to a parameter of ``kind`` (see settings.FieldSpec)."""
    if kind == 'float' and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind in ('str', 'enum', 'poly', 'poly_tuple') and not isinstance(value, str):
        return str(value)
    if kind == 'floats' and isinstance(value, list | tuple):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value
