# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Per-sample publishers and the ``Float64MultiArray`` of labelled parts the nodes publish
(:func:`float_array`, read back by :func:`array_parts`).
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from typing import Any

from rclpy.node import Node

from gpc_ros.nodes.qos import lockstep_qos


def create_sample_publisher(node: Node, msg_type: type, topic: str) -> Any:
    """A publisher with :func:`lockstep_qos`, for topics that carry one message per sample."""
    return node.create_publisher(msg_type, topic, lockstep_qos())


_LAYOUTS: dict[tuple[tuple[str, int], ...], Any] = {}
"""float_array's layouts by ``((label, size), ...)``: built once, shared by the messages (a
message is serialized at publish; nobody changes a published layout)."""


def float_array(parts: Sequence[tuple[str, Sequence[float]]]) -> Any:
    """A ``Float64MultiArray`` of labelled parts: one dimension per part (label, size), the
    data concatenated in order."""
    from std_msgs.msg import (  # noqa: PLC0415
        Float64MultiArray,
        MultiArrayDimension,
        MultiArrayLayout,
    )

    data = array('d')
    for _, values in parts:
        data.extend(map(float, values))
    key = tuple((label, len(values)) for label, values in parts)
    layout = _LAYOUTS.get(key)
    if layout is None:
        layout = MultiArrayLayout(
            dim=[MultiArrayDimension(label=label, size=size, stride=1) for label, size in key]
        )
        if len(_LAYOUTS) < 256:  # a handful per node; bounded in any case
            _LAYOUTS[key] = layout
    msg = Float64MultiArray()
    msg.layout = layout
    msg.data = data
    return msg


def array_parts(msg: Any) -> dict[str, list[float]]:
    """The labelled parts of a :func:`float_array` message."""
    data = list(msg.data)
    parts: dict[str, list[float]] = {}
    offset = 0
    for dim in msg.layout.dim:
        parts[dim.label] = data[offset : offset + dim.size]
        offset += dim.size
    return parts
