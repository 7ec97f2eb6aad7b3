# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The Jazzy ``main()`` pattern shared by every node, and small helpers for node files."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import ok, try_shutdown


class StopNode(Exception):  # noqa: N818  (a control-flow signal, not an error)
    """Raise from a callback to leave ``spin`` and exit with code 0."""


def run_node(
    factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    linger_s: float = 0.3,
) -> int:
    """Init rclpy, build the node, spin until SIGINT/SIGTERM/:class:`StopNode`, clean up.

    A node that cannot be built (a bad parameter value, an existing bag) prints
    ``<node>: error: <reason>`` and the exit code is 1.

    Parameters
    ----------
    factory
        Builds the node (the node class itself, usually).
    args
        Command-line arguments for ``rclpy.init`` (``--ros-args ...``).
    linger_s
        After :class:`StopNode`, keep spinning this long so reliable messages get delivered.
    """
    rclpy.init(args=list(args) if args is not None else None)
    node: Node | None = None
    try:
        try:
            node = factory()
        except Exception as exc:
            print(f'{getattr(factory, "__name__", "node")}: error: {exc}', file=sys.stderr)
            return 1
        try:
            rclpy.spin(node)
        except StopNode:
            end = node.get_clock().now().nanoseconds + int(linger_s * 1e9)
            while ok() and node.get_clock().now().nanoseconds < end:
                rclpy.spin_once(node, timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # A SIGINT can shut the context down while the executor is inside take_message, which
        # then raises a RuntimeError from the bindings: that is the shutdown, not a failure.
        # The signal handler may not have finished shutting the context down yet when the
        # error surfaces ('Unable to convert call argument ...'): give it a moment.
        deadline = time.monotonic() + 1.0
        while ok() and time.monotonic() < deadline:
            time.sleep(0.01)
        if ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        try_shutdown()
    return 0
