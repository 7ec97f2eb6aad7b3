# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Parameter values as plain Python and as a ROS 2 params file (shared by recorder and CLI)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterValue
from rclpy.parameter import parameter_value_to_python


def to_python(value: ParameterValue) -> Any:
    """A ``ParameterValue`` as bool/int/float/str/list (arrays become lists), None if not set."""
    python = parameter_value_to_python(value)
    if python is not None and not isinstance(python, bool | int | float | str):
        python = list(python)
    return python


def params_document(node_name: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """``{node_name: {'ros__parameters': {...}}}``, dotted names nested as a params file."""
    tree: dict[str, Any] = {}
    for name in sorted(values):
        branch = tree
        *parents, leaf = name.split('.')
        for part in parents:
            branch = branch.setdefault(part, {})
        branch[leaf] = values[name]
    return {node_name: {'ros__parameters': tree}}


def params_yaml(node_name: str, values: Mapping[str, Any]) -> str:
    """The YAML text of :func:`params_document` (loadable with ``--params-file``)."""
    return yaml.safe_dump(params_document(node_name, values), sort_keys=False)
