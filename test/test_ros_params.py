"""ConfigParameters: dataclass config <-> ROS parameters, validated in a real rclpy node."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

pytest.importorskip('rclpy')

import rclpy
from rcl_interfaces.msg import ParameterType
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import try_shutdown

from gpc_ros.core.poly import Poly, parse_poly
from gpc_ros.nodes.params import ConfigParameters


@dataclass(frozen=True, slots=True)
class Limits:
    u_min: float = -math.inf
    u_max: float = math.inf

    def __post_init__(self) -> None:
        if not self.u_min < self.u_max:
            msg = f'u_min: must be below u_max={self.u_max!r}, got {self.u_min!r}'
            raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class ToyConfig:
    order: int = field(default=2, metadata={'doc': 'model order', 'read_only': True})
    gain: float = field(default=1, metadata={'doc': 'loop gain', 'range': (0.0, 10.0)})
    lam_rel: float | None = None
    name: str = 'toy'
    C: Poly = field(default_factory=lambda: parse_poly('1 - 0.8q^-1'))
    D: Poly | None = None
    weights: tuple[float, ...] = (1.0, 0.5)
    topics: tuple[str, ...] = ()
    enabled: bool = True
    limits: Limits = field(default_factory=Limits)
    cache: Any = field(default=None, metadata={'ros': False})

    def __post_init__(self) -> None:
        if self.C[0] != 1.0:
            msg = f'C: must be monic, got {self.C.tolist()!r}'
            raise ValueError(msg)
        if self.order == 0 and self.gain > 5.0:
            msg = f'gain: must be at most 5 for order 0, got {self.gain!r}'
            raise ValueError(msg)


@pytest.fixture
def node(ros_domain_id: int) -> Iterator[Node]:
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    toy = Node('toy', context=context, parameter_overrides=[Parameter('limits.u_max', value=2.0)])
    try:
        yield toy
    finally:
        toy.destroy_node()
        try_shutdown(context=context)


def test_declares_every_field_with_type_descriptor_and_overrides(node: Node) -> None:
    params = ConfigParameters(node, ToyConfig())
    assert params.config.limits.u_max == 2.0  # the start-up override went into the config
    expected = {
        'order': ParameterType.PARAMETER_INTEGER,
        'gain': ParameterType.PARAMETER_DOUBLE,
        'lam_rel': ParameterType.PARAMETER_DOUBLE,
        'name': ParameterType.PARAMETER_STRING,
        'C': ParameterType.PARAMETER_STRING,
        'D': ParameterType.PARAMETER_STRING,
        'weights': ParameterType.PARAMETER_DOUBLE_ARRAY,
        'topics': ParameterType.PARAMETER_STRING_ARRAY,
        'enabled': ParameterType.PARAMETER_BOOL,
        'limits.u_min': ParameterType.PARAMETER_DOUBLE,
        'limits.u_max': ParameterType.PARAMETER_DOUBLE,
    }
    for name, ros_type in expected.items():
        assert node.describe_parameter(name).type == ros_type, name
    assert not node.has_parameter('cache')
    assert node.get_parameter('gain').value == 1.0
    assert node.get_parameter('C').value == '1.0, -0.8'
    assert math.isnan(node.get_parameter('lam_rel').value)
    assert node.get_parameter('D').value == ''
    assert node.get_parameter('topics').value == []
    gain = node.describe_parameter('gain')
    assert gain.description == 'loop gain'
    assert gain.floating_point_range[0].to_value == 10.0
    assert node.describe_parameter('order').read_only


def test_valid_change_reaches_on_change_and_keeps_other_fields(node: Node) -> None:
    seen: list[ToyConfig] = []
    params = ConfigParameters(node, ToyConfig(), on_change=seen.append)
    results = node.set_parameters(
        [
            Parameter('gain', value=2.5),
            Parameter('C', value='(1-0.5q^-1)^2'),
            Parameter('lam_rel', value=0.1),
            Parameter('topics', value=['y', 'u']),
            Parameter('limits.u_min', value=-1.0),
        ]
    )
    assert [r.successful for r in results] == [True] * 5
    config = params.config
    assert seen[-1] is config
    assert config.gain == 2.5
    np.testing.assert_array_equal(config.C, [1.0, -1.0, 0.25])
    assert config.lam_rel == 0.1
    assert config.topics == ('y', 'u')
    assert config.limits == Limits(-1.0, 2.0)
    assert config.weights == (1.0, 0.5)


def test_rejections_carry_the_dataclass_message_and_leave_config_unchanged(node: Node) -> None:
    seen: list[ToyConfig] = []
    params = ConfigParameters(node, ToyConfig(), on_change=seen.append)
    before = params.config
    (bad_poly,) = node.set_parameters([Parameter('C', value='2 - q^-1')])
    assert not bad_poly.successful
    assert 'C: must be monic' in bad_poly.reason
    (unparsable,) = node.set_parameters([Parameter('C', value='1 - 0.8x^-1')])
    assert not unparsable.successful
    (bad_limits,) = node.set_parameters([Parameter('limits.u_min', value=3.0)])
    assert not bad_limits.successful
    assert 'u_min' in bad_limits.reason
    assert '3.0' in bad_limits.reason
    (out_of_range,) = node.set_parameters([Parameter('gain', value=11.0)])
    assert not out_of_range.successful
    (wrong_type,) = node.set_parameters([Parameter('gain', value=3)])
    assert not wrong_type.successful
    (read_only,) = node.set_parameters([Parameter('order', value=3)])
    assert not read_only.successful
    assert params.config is before
    assert seen == []


def test_two_configs_on_one_node_accept_each_others_names(node: Node) -> None:
    toy = ConfigParameters(node, ToyConfig())
    other = ConfigParameters(node, Limits(0.0, 1.0), prefix='other.')
    result = node.set_parameters_atomically(
        [Parameter('gain', value=3.0), Parameter('other.u_max', value=4.0)]
    )
    assert result.successful
    assert toy.config.gain == 3.0
    assert other.config.u_max == 4.0


def test_invalid_startup_override_raises_value_error(ros_domain_id: int) -> None:
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    toy = Node('toy', context=context, parameter_overrides=[Parameter('C', value='3, 1')])
    try:
        with pytest.raises(ValueError, match='C: must be monic'):
            ConfigParameters(node=toy, default=ToyConfig())
    finally:
        toy.destroy_node()
        try_shutdown(context=context)


def test_extra_validate_hook_rejects(node: Node) -> None:
    def validate(config: ToyConfig) -> None:
        if config.name == 'forbidden':
            msg = f'name: not allowed, got {config.name!r}'
            raise ValueError(msg)

    ConfigParameters(node, ToyConfig(), validate=validate)
    (result,) = node.set_parameters([Parameter('name', value='forbidden')])
    assert not result.successful
    assert result.reason == "name: not allowed, got 'forbidden'"
