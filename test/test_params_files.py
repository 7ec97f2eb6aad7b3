"""Every params file loads into every node it names (rclpy's own --params-file parsing)."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

pytest.importorskip('rclpy')

import rclpy
from rclpy.context import Context

from gpc_ros.settings import current_values
from gpc_ros.stack import NODE_NAMES, build_stack, load_params_file

PARAMS = Path(__file__).resolve().parents[1] / 'params'
CLASSES = {
    'plant': 'PlantNode',
    'estimator': 'EstimatorNode',
    'controller': 'ControllerNode',
    'supervisor': 'SupervisorNode',
    'scenario': 'ScenarioNode',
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
            module = importlib.import_module(f'gpc_ros.nodes.{name}_node')
            cls = getattr(module, CLASSES[name])
            node = _build(cls, context)
            try:
                if name == 'controller':
                    assert current_values(node.params.config) == current_values(
                        stack.controller.config
                    )
                elif name == 'estimator':
                    assert stack.estimator is not None
                    assert current_values(node.params.config) == current_values(
                        stack.estimator.config
                    )
                elif name == 'plant':
                    assert current_values(node.plant.config) == current_values(stack.plant.config)
                elif name == 'scenario':
                    assert node.schedule.n_samples == stack.schedule.n_samples
            finally:
                node.destroy_node()
    finally:
        context.try_shutdown()


def _build(cls: type, context: Context) -> rclpy.node.Node:
    """Instantiate a node class in ``context`` (the classes call ``Node.__init__(name)``)."""
    init = rclpy.node.Node.__init__

    def patched(self: rclpy.node.Node, name: str, **kwargs: object) -> None:
        init(self, name, context=context, **kwargs)  # type: ignore[arg-type]

    rclpy.node.Node.__init__ = patched  # type: ignore[method-assign]
    try:
        return cls()  # type: ignore[no-any-return]
    finally:
        rclpy.node.Node.__init__ = init  # type: ignore[method-assign]
