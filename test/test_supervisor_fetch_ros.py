# mypy: disable-error-code="no-untyped-call"
"""The supervisor node's start-up read of the controller's parameters survives a lost response.

Over real DDS, the supervisor node in its own process against a stand-in controller node in
the test process whose parameter service loses its first ``list_parameters`` answer, as rmw
does when it sends a response before the server has matched the client's response reader
(``failed to send response (timeout): client will not receive response``, seen in a fresh-clone
run of ``test_bag_ros``: the supervisor never got its config, never became ready, and the
plant gave up after 30 s waiting for every node). The supervisor asks again after
``FETCH_RETRY_S`` and supervises; before, it waited forever.
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import try_shutdown
from ros_helpers import process_group, wait_until

from gpc_ros.nodes.supervisor_node import FETCH_RETRY_S


class LostResponseError(Exception):
    """Raised by the stand-in's first list_parameters callback: rclpy sends no response."""


def test_a_lost_start_up_response_is_asked_again(ros_domain_id: int, tmp_path: Path) -> None:
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = Node('stand_in_controller', context=context)
    lists: list[int] = []
    (service,) = [s for s in node.services if s.srv_name.endswith('/list_parameters')]
    answer = service.callback

    def lose_the_first(request: Any, response: Any) -> Any:
        lists.append(1)
        if len(lists) == 1:
            raise LostResponseError
        return answer(request, response)

    service.callback = lose_the_first
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            with contextlib.suppress(LostResponseError):
                executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        with process_group(ros_domain_id, tmp_path) as group:
            argv = ['--ros-args', '-p', 'enabled:=true']
            argv += ['-p', 'controller_node:=stand_in_controller']
            sup = group.start_module('supervisor', 'gpc_ros.nodes.supervisor_node', *argv)
            wait_until(
                lambda: 'supervising /stand_in_controller' in sup.output(),
                FETCH_RETRY_S + 30.0,
                'the supervisor to read the stand-in controller',
            )
            out = sup.output()
            assert len(lists) == 2, out
            assert 'a response lost at start-up): asking again' in out
    finally:
        stop.set()
        spinner.join(timeout=5)
        executor.shutdown()
        node.destroy_node()
        try_shutdown(context=context)
