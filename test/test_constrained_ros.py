"""The ``constraints.*`` parameters in a real rclpy node (issue 17): declared with descriptions
and ranges, settable at run time, bad values refused naming the parameter."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

pytest.importorskip('rclpy')

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import try_shutdown

from gpc_ros.control.constrained_gpc import GPCConstraints
from gpc_ros.control.gpc import GPCConfig
from gpc_ros.nodes.params import ConfigParameters


@pytest.fixture
def node(ros_domain_id: int) -> Iterator[Node]:
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    controller = Node(
        'controller',
        context=context,
        parameter_overrides=[Parameter('constraints.u_max', value=100.0)],
    )
    try:
        yield controller
    finally:
        controller.destroy_node()
        try_shutdown(context=context)


def test_constraints_parameters_in_a_node(node: Node) -> None:
    seen: list[GPCConfig] = []
    params = ConfigParameters(node, GPCConfig(), on_change=seen.append)
    assert params.config.constraints == GPCConstraints(u_max=100.0)
    for name in ('u_min', 'u_max', 'du_max', 'y_min', 'y_max', 'slack_weight'):
        descriptor = node.describe_parameter(f'constraints.{name}')
        assert descriptor.description and not descriptor.read_only
    (weight_range,) = node.describe_parameter('constraints.slack_weight').floating_point_range
    assert (weight_range.from_value, weight_range.to_value) == (1e-6, 1e12)
    (ok,) = node.set_parameters([Parameter('constraints.du_max', value=2.5)])
    assert ok.successful
    assert seen[-1].constraints == GPCConstraints(u_max=100.0, du_max=2.5)
    (bad,) = node.set_parameters([Parameter('constraints.u_min', value=150.0)])
    assert not bad.successful and 'constraints.u_min' in bad.reason and '150.0' in bad.reason
    (out_of_range,) = node.set_parameters([Parameter('constraints.slack_weight', value=0.0)])
    assert not out_of_range.successful
    assert params.config.constraints == GPCConstraints(u_max=100.0, du_max=2.5)
