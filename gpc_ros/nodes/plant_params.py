# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The parameters of a simulated plant, declared alike by each node that runs one (the plant
node and the outside-sim node): ``plant`` (read-only, a model of
:data:`gpc_ros.scenario.params_files.PLANT_NAMES`) and the plant's config fields (those with a
setter on the plant dynamic, the rest read-only). Imports rclpy; may import the parameter layer
(:mod:`gpc_ros.nodes.params`) and ``gpc_ros.scenario``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.scenario.params_files import PLANT_NAMES
from gpc_ros.scenario.plant import default_plant, live_fields, node_metadata

__all__ = ['declare_plant']


def declare_plant(
    node: Node, on_change: Callable[[Any], None]
) -> tuple[str, ConfigParameters[Any]]:
    """Declare ``plant`` and the config fields of that plant on ``node``.

    Parameters
    ----------
    node
        The node that simulates the plant.
    on_change
        Called with the new, validated plant config after an accepted parameter change.

    Returns
    -------
    tuple
        The plant's name and the parameters of its config (``.config`` is the start config).

    Raises
    ------
    ValueError
        For an unknown plant name, or start-up values that do not make a valid config.
    """
    name = node.declare_parameter(
        'plant',
        'stirred_tank',
        ParameterDescriptor(description=f'plant model: {", ".join(PLANT_NAMES)}', read_only=True),
    ).value
    base = default_plant(name)
    params = ConfigParameters(
        node,
        base.config,
        metadata=node_metadata('plant', base.config, live=live_fields(base)),
        on_change=on_change,
    )
    return name, params
