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
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown

from gpc_ros.nodes.launch_env import RT_PRIORITY_ENV
from gpc_ros.nodes.stop import STOP_SIGNALS, take_signals

EXECUTOR_ENV = 'GPC_ROS_EXECUTOR'
"""Environment variable choosing the executor of node processes: ``events`` (default) or
``single`` (rclpy's ``SingleThreadedExecutor``)."""


def real_time_priority() -> None:
    """Put this process (and the threads it starts: Fast DDS's, the executor's) on
    ``SCHED_RR`` at the priority ``GPC_ROS_RT_PRIORITY`` names, as a control loop on a plant's
    computer would run; nothing when it is unset. It needs ``CAP_SYS_NICE`` (root).

    Raises
    ------
    ValueError
        For a value that is not an integer from 1 to 99.
    """
    value = os.environ.get(RT_PRIORITY_ENV, '')
    if not value:
        return
    try:
        priority = int(value)
    except ValueError:
        priority = 0
    if not 1 <= priority <= 99:
        msg = f'{RT_PRIORITY_ENV}: expected an integer from 1 to 99, got {value!r}'
        raise ValueError(msg)
    try:
        os.sched_setscheduler(0, os.SCHED_RR, os.sched_param(priority))
    except PermissionError:
        print(
            f'{RT_PRIORITY_ENV}={priority}: not permitted here (needs CAP_SYS_NICE); '
            'running at the normal priority',
            file=sys.stderr,
        )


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


def spin(executor: Any, stop: threading.Event | None = None, period_s: float = 0.1) -> None:
    """Spin ``executor`` until ``stop`` is set (a stop signal, see :class:`StopSignals`), the
    context shuts down, or a callback raises.

    One ``spin_once`` at a time, so a stop request is seen within ``period_s`` (the events
    executor's ``spin_once`` returns after one callback; its ``spin()`` does not return on
    shutdown in rclpy 7.1.6, and ``SingleThreadedExecutor.spin()`` looks only at the context).
    """
    while ok() and not (stop is not None and stop.is_set()):
        executor.spin_once(period_s)


def import_now(*modules: str) -> None:
    """Import ``modules`` now, before the node says it is ready (creates its ``done``
    publisher): the heavy imports the cores defer to their first use (``scipy.linalg.lapack``
    of the first GPC/PP design, 0.2-0.5 s; ``scipy.optimize`` of the supervisor's first curve
    fit, 0.5 s; ``scipy.stats`` of its monitor's first noise floor, 0.5-1 s) are then done
    while the plant waits for the node, not inside a sample's answer.

    Not in a thread: a background import raced the first sample that needed it (the plant
    starts as soon as every node is ready), which then waited on the import lock inside its
    answer: a restarted supervisor held its ``done`` past a 0.3 s lock-step timeout about 32
    samples after it joined, in 2 of 2 runs on a loaded machine.
    """
    for name in modules:
        importlib.import_module(name)


STOP_GRACE_S = 5.0
"""Seconds a node process may take to leave its executor and clean up after a stop signal
(SIGINT/SIGTERM) before :func:`run_node`'s watchdog ends it."""


class StopSignals:
    """SIGINT and SIGTERM ask the node to stop (:func:`gpc_ros.nodes.stop.take_signals`):
    :attr:`requested` is set, nothing else.

    rclpy's own handlers are not used (``SignalHandlerOptions.NO``): they shut every context
    down from a thread of their own at the moment the signal comes, under whatever the main
    thread is doing (a publish, a ``take_message``, the node's construction: errors from the
    bindings), and before the node's own shutdown could log (the recorder's last line: "Failed
    to publish log message to rosout: publisher's context is invalid"). Here the node leaves
    its executor (:func:`spin` looks at :attr:`requested` between callbacks), is destroyed
    while the context is valid, and the context is shut down last.

    A signal ignored when the process started (a parent started in the background without
    job control: ``cmd &`` in a script) is taken over too: a node always stops on SIGINT (so
    did rclpy's handler, but only from ``rclpy.init()`` on). A SIGINT sent before that was
    discarded by the kernel: the processes this package starts reset SIGINT to its default in
    the child (:func:`gpc_ros.nodes.processes.node_child_setup`).

    :attr:`requested` is set by the Python-level handler, which runs in the main thread between
    bytecodes; the watchdog of :func:`run_node` also learns of the signal from
    :func:`signal.set_wakeup_fd` (written by the C-level handler at once), so a main thread
    that never returns to Python is still ended.
    """

    def __init__(self) -> None:
        self.requested = take_signals()


def _stop_watchdog(name: str, grace_s: float, stop: threading.Event) -> None:
    """End the process ``grace_s`` after a stop request, if it is still here.

    A stop request is ``stop`` (:class:`StopSignals`), the context shutting down, or a stop
    signal seen through :func:`signal.set_wakeup_fd` (written by the C-level handler, so also
    when the main thread never gets back to Python to run the handler). The watchdog makes a
    stop request always end the process, says so, and prints every thread's stack (where it
    hung) to stderr.
    """
    if threading.current_thread() is threading.main_thread():
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
        wanted = set(STOP_SIGNALS)

        def on_signal() -> None:
            while not wanted & set(os.read(read_fd, 64)):
                pass
            stop.set()

        threading.Thread(target=on_signal, name='stop-signal', daemon=True).start()

    def watch() -> None:
        while ok() and not stop.wait(0.2):
            pass
        time.sleep(grace_s)
        print(
            f'{name}: still running {grace_s} s after the stop request (stuck in the '
            'executor); exiting',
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
    ``<node>: error: <reason>`` and the exit code is 1. A stop signal (:class:`StopSignals`)
    that comes while the node is being built stops it once it is built.

    Parameters
    ----------
    factory
        Builds the node (the node class itself, usually).
    args
        Command-line arguments for ``rclpy.init`` (``--ros-args ...``).
    linger_s
        After :class:`StopNode`, keep spinning this long so reliable messages get delivered.
    stop_grace_s
        After a stop request, end the process if it is still here this much later
        (see :func:`_stop_watchdog`; the recorder gives its bag's close longer).
    """
    stop = StopSignals().requested
    if stop.is_set():  # a stop signal during the imports (gpc_ros.nodes.entry)
        return 0
    try:
        real_time_priority()
    except ValueError as exc:
        print(f'{getattr(factory, "__name__", "node")}: error: {exc}', file=sys.stderr)
        return 1
    rclpy.init(
        args=list(args) if args is not None else None,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    node: Node | None = None
    executor: Any = None
    code = 0
    try:
        try:
            executor = make_executor()
            node = factory()
        except Exception as exc:
            print(f'{getattr(factory, "__name__", "node")}: error: {exc}', file=sys.stderr)
            return 1
        executor.add_node(node)
        _stop_watchdog(node.get_name(), stop_grace_s, stop)
        try:
            spin(executor, stop)
        except NodeFailure as exc:
            print(f'{type(node).__name__}: error: {exc}', file=sys.stderr)
            code = 1
        except StopNode:
            end = node.get_clock().now().nanoseconds + int(linger_s * 1e9)
            while ok() and not stop.is_set() and node.get_clock().now().nanoseconds < end:
                executor.spin_once(0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # a KeyboardInterrupt raised by hand; the context shut down by someone else
    finally:
        # The clean-up below calls into rclpy and Fast DDS holding the GIL, where the watchdog
        # thread could not run: faulthandler's own thread needs no GIL, prints every thread's
        # stack and ends the process (code 1).
        faulthandler.dump_traceback_later(stop_grace_s + 1.0, exit=True, file=sys.stderr)
        if executor is not None:
            executor.shutdown()  # its callbacks off the node's entities before they go
        if node is not None:
            # the last node of the context takes the Fast DDS participant with it (rmw's
            # context reference count): its transports, threads and shared memory go here
            node.destroy_node()  # the context still valid: its last log lines go out
        try_shutdown()
        # What is left is the interpreter's own finalization (the garbage collector, the
        # modules' teardown): 1-7 s on a loaded machine, not a hang. Timed, it ended healthy
        # nodes with code 1 ("Timeout ... <no Python frame>", docs/node-stop.md).
        faulthandler.cancel_dump_traceback_later()
    return code


def shutdown_context() -> None:
    """``try_shutdown``, but a SIGINT that shuts the context down between its check and its
    shutdown (rclpy's signal handling runs in a thread of its own) is not a failure.

    For processes that keep rclpy's signal handlers (``gpc-ros bag play``); :func:`run_node`
    does not use them.
    """
    try:
        try_shutdown()
    except RuntimeError:  # RCLError: 'rcl_shutdown already called on the given context'
        if ok():
            raise
