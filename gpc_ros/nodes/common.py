# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The Jazzy ``main()`` pattern shared by every node, and small helpers for node files."""

from __future__ import annotations

import faulthandler
import importlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import ok, try_shutdown

EXECUTOR_ENV = 'GPC_ROS_EXECUTOR'
"""Environment variable choosing the executor of node processes: ``events`` (default) or
``single`` (rclpy's ``SingleThreadedExecutor``)."""


def make_executor() -> Any:
    """The executor of a node process: rclpy's C++ ``EventsExecutor`` unless
    ``GPC_ROS_EXECUTOR=single``.

    The events executor runs callbacks from rmw events instead of rebuilding a wait set of every
    entity (each node has seven parameter and type-description services) in Python for every
    message: the lock-step stack runs about twice as fast with it. Drive it with :func:`spin`
    (its own ``spin()`` does not return on shutdown in rclpy 7.1.6).
    """
    choice = os.environ.get(EXECUTOR_ENV, 'events')
    if choice not in {'events', 'single'}:
        msg = f"{EXECUTOR_ENV}: expected 'events' or 'single', got {choice!r}"
        raise ValueError(msg)
    if choice == 'events':
        try:
            from rclpy.experimental.events_executor import EventsExecutor  # noqa: PLC0415
        except ImportError:  # an rclpy without it
            pass
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def spin(executor: Any, period_s: float = 0.1) -> None:
    """Spin ``executor`` until the context shuts down (SIGINT/SIGTERM) or a callback raises."""
    if isinstance(executor, SingleThreadedExecutor):
        executor.spin()
        return
    while ok():
        executor.spin_once(period_s)


def preload(*modules: str) -> threading.Thread:
    """Import ``modules`` in a daemon thread: the heavy imports the cores defer to their first
    use (``scipy.linalg.lapack`` of the first GPC/PP design, 0.2-0.5 s; ``scipy.optimize`` of
    the supervisor's first curve fit, 0.5 s) are then done while the plant still waits for the
    other nodes, not inside a sample's answer (in real time that sample would be late)."""

    def load() -> None:
        for name in modules:
            importlib.import_module(name)

    thread = threading.Thread(target=load, name='preload', daemon=True)
    thread.start()
    return thread


STOP_GRACE_S = 5.0
"""Seconds a node process may take to return from its executor and clean up after the context
shut down (SIGINT/SIGTERM) before :func:`run_node`'s watchdog ends it."""


def _stop_watchdog(name: str, grace_s: float) -> None:
    """End the process ``grace_s`` after a stop request, if it is still here.

    A stop request is the context shutting down (SIGINT, SIGTERM) or a SIGINT reaching the
    process (seen through :func:`signal.set_wakeup_fd`, so also when rclpy's own handling of
    the signal never shuts the context down). Seen about once in 50 runs of the suite, and
    once in 7 runs of a test that stops and continues the controller (SIGSTOP/SIGCONT): a
    node did not return from the events executor after SIGINT and hung until SIGKILL, the
    second time without its context shutting down. The cause is not found; the watchdog makes
    a stop request always end the process, says so, and prints every thread's stack (where
    it hung) to stderr.
    """
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)
        # rclpy's handler calls Python's (SIGINT's default), which writes the wakeup byte
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

        def on_signal() -> None:
            while signal.SIGINT not in os.read(read_fd, 64):
                pass
            stop.set()

        threading.Thread(target=on_signal, name='stop-signal', daemon=True).start()

    def watch() -> None:
        while ok() and not stop.wait(0.2):
            pass
        time.sleep(grace_s)
        print(
            f'{name}: still running {grace_s} s after shutdown (stuck in the executor); exiting',
            file=sys.stderr,
            flush=True,
        )
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        os._exit(0)

    threading.Thread(target=watch, name='stop-watchdog', daemon=True).start()


class StopNode(Exception):  # noqa: N818  (a control-flow signal, not an error)
    """Raise from a callback to leave ``spin`` and exit with code 0."""


class NodeFailure(Exception):  # noqa: N818  (the node's own verdict, printed as such)
    """Raise from a callback to stop the node: ``<node>: error: <message>``, exit code 1."""


def run_node(
    factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    linger_s: float = 0.3,
    stop_grace_s: float = STOP_GRACE_S,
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
    stop_grace_s
        After the context shut down, end the process if it is still here this much later
        (see :func:`_stop_watchdog`; the recorder gives its bag's close longer).
    """
    rclpy.init(args=list(args) if args is not None else None)
    node: Node | None = None
    code = 0
    try:
        try:
            executor = make_executor()
            node = factory()
        except Exception as exc:
            print(f'{getattr(factory, "__name__", "node")}: error: {exc}', file=sys.stderr)
            return 1
        executor.add_node(node)
        _stop_watchdog(node.get_name(), stop_grace_s)
        try:
            spin(executor)
        except NodeFailure as exc:
            print(f'{type(node).__name__}: error: {exc}', file=sys.stderr)
            code = 1
        except StopNode:
            end = node.get_clock().now().nanoseconds + int(linger_s * 1e9)
            while ok() and node.get_clock().now().nanoseconds < end:
                executor.spin_once(0.05)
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
        shutdown_context()
    return code


def shutdown_context() -> None:
    """``try_shutdown``, but a SIGINT that shuts the context down between its check and its
    shutdown (rclpy's signal handling runs in a thread of its own) is not a failure."""
    try:
        try_shutdown()
    except RuntimeError:  # RCLError: 'rcl_shutdown already called on the given context'
        if ok():
            raise
