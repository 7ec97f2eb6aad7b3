# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The bag player of ``gpc-ros bag play`` (:mod:`gpc_ros.bag.play`): a node ``bag_player``
with one publisher per played topic, publishing the recorded CDR bytes on the wall clock."""

from __future__ import annotations

import importlib
import sys
import time
from collections.abc import Mapping
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import ok

from gpc_ros.bag.io import BagError
from gpc_ros.bag.play import DURABLE_TOPICS, Plan, PlayOptions
from gpc_ros.nodes.common import shutdown_context
from gpc_ros.nodes.qos import diagnostics_qos, lockstep_qos


def message_class(msgtype: str) -> type:
    """``'std_msgs/msg/Float64'`` -> the rclpy message class; a :class:`BagError` naming the
    type when its Python package is not installed."""
    package, _, name = msgtype.rpartition('/')
    module_name = package.replace('/', '.')
    try:
        cls: type = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError):
        msg = f'cannot play {msgtype}: its message package {module_name} is not installed'
        raise BagError(msg) from None
    return cls


def _missing(node: Node, publishers: Mapping[str, Any], options: PlayOptions) -> list[str]:
    counts = options.subscriber_counts(list(publishers))
    missing = [
        f'{counts[topic]} subscribers of {topic}'
        for topic, pub in publishers.items()
        if pub.get_subscription_count() < counts[topic]
    ]
    missing += [f'a publisher of {t}' for t in options.wait_for if node.count_publishers(t) == 0]
    return missing


def play(plan: Plan, options: PlayOptions) -> int:
    """Publish ``plan`` (once, or until Ctrl-C with ``options.loop``); returns the exit code:
    0 done, 1 the subscribers waited for did not come, 130 interrupted."""
    classes = {topic: message_class(msgtype) for topic, msgtype in plan.types.items()}
    rclpy.init(args=None)
    node = Node('bag_player')
    publishers: dict[str, Any] = {}
    try:
        for topic, cls in classes.items():
            qos = diagnostics_qos() if topic in DURABLE_TOPICS else lockstep_qos()
            publishers[topic] = node.create_publisher(cls, topic, qos)
        deadline = time.monotonic() + options.wait_timeout_s
        while missing := _missing(node, publishers, options):
            if not ok():
                return 130
            if time.monotonic() > deadline:
                print(
                    f'gpc-ros bag play: gave up after {options.wait_timeout_s} s waiting for '
                    f'{", ".join(missing)}',
                    file=sys.stderr,
                )
                return 1
            time.sleep(0.02)
        time.sleep(options.delay_s)
        played = 0
        started = time.monotonic()
        while True:
            count = _play_once(plan, publishers, options.rate)
            played += count
            if count < len(plan.messages):  # SIGINT/SIGTERM shut the context down
                return 130
            if not options.loop:
                break
        for pub in publishers.values():
            pub.wait_for_all_acked(Duration(seconds=options.ack_timeout_s))
        elapsed = time.monotonic() - started
        print(
            f'played {played} messages on {len(publishers)} topics in {elapsed:.3f} s '
            f'(rate {options.rate:g})'
        )
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        node.destroy_node()
        shutdown_context()


def _play_once(plan: Plan, publishers: Mapping[str, Any], rate: float) -> int:
    """Publish the plan once on the wall clock; returns how many messages went out (fewer
    than all when the context was shut down by a signal)."""
    start = time.monotonic()
    for index, message in enumerate(plan.messages):
        due = start + message.offset_ns * 1e-9 / rate
        while (wait := due - time.monotonic()) > 0 and ok():
            time.sleep(min(wait, 0.1))
        if not ok():
            return index
        publishers[message.topic].publish(message.raw)
    return len(plan.messages)
