"""Every params file loads into every node it names (rclpy's own --params-file parsing)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip('rclpy')

import rclpy
from rclpy.context import Context
from rclpy.node import Node

from gpc_ros.core.settings import current_values
from gpc_ros.nodes.controller_node import ControllerNode
from gpc_ros.nodes.estimator_node import EstimatorNode
from gpc_ros.nodes.plant_node import PlantNode
from gpc_ros.nodes.scenario_node import ScenarioNode
from gpc_ros.nodes.supervisor_node import SupervisorNode
from gpc_ros.scenario.params_files import NODE_NAMES, load_params_file
from gpc_ros.scenario.stack import build_stack

PARAMS = Path(__file__).resolve().parents[1] / 'params'
CLASSES: dict[str, Callable[[], Node]] = {
    'plant': PlantNode,
    'estimator': EstimatorNode,
    'controller': ControllerNode,
    'supervisor': SupervisorNode,
    'scenario': ScenarioNode,
}


@pytest.mark.parametrize('path', sorted(PARAMS.glob('*.yaml')), ids=lambda p: p.stem)
def test_params_file_loads_into_each_node(path: Path, ros_domain_id: int) -> None:
    params = load_params_file(path)
    stack = build_stack(params)
    context = Context()
    rclpy.init(
        context=context,
        domain_id=ros_domain_id,
        args=['--ros-args', '--params-file', str(path), '--disable-external-lib-logs'],
    )
    try:
        for name in NODE_NAMES:
            if name not in params:
                continue
            node = _build(CLASSES[name], context)
            try:
                if name == 'controller':
                    assert isinstance(node, ControllerNode)
                    assert current_values(node.params.config) == current_values(
                        stack.controller.config
                    )
                elif name == 'estimator':
                    assert isinstance(node, EstimatorNode)
                    assert stack.estimator is not None
                    assert current_values(node.params.config) == current_values(
                        stack.estimator.config
                    )
                elif name == 'plant':
                    assert isinstance(node, PlantNode)
                    assert current_values(node.plant.config) == current_values(stack.plant.config)
                elif name == 'scenario':
                    assert isinstance(node, ScenarioNode)
                    assert node.schedule.n_samples == stack.schedule.n_samples
            finally:
                node.destroy_node()
    finally:
        context.try_shutdown()


def _build(cls: Callable[[], Node], context: Context) -> Node:
    """Instantiate a node class in ``context`` (the classes call ``Node.__init__(name)``)."""
    init = Node.__init__

    def patched(self: Node, node_name: str, **kwargs: Any) -> None:
        init(self, node_name, context=context, **kwargs)

    Node.__init__ = patched  # type: ignore[method-assign]
    try:
        return cls()
    finally:
        Node.__init__ = init  # type: ignore[method-assign]
