"""The stop signals of a node process, taken over before anything heavy is imported.

SIGINT and SIGTERM only set :data:`requested`: the node leaves its executor between two
callbacks, is destroyed while its context is valid, and the context goes last (see
:func:`gpc_ros.nodes.common.run_node` and docs/node-stop.md). Imports nothing but the
standard library: :mod:`gpc_ros.nodes.entry` calls :func:`take_signals` before it imports a
node module (numpy, scipy, rclpy: up to seconds on a loaded machine). During those imports a
signal also raises ``KeyboardInterrupt``, to cut them short, but Python itself can swallow
that exception (``Exception ignored in: <function _get_module_lock.<locals>.cb>``: seen in 3
of 1400 start/SIGINT cycles), and the node then ran on as if no signal had come: the flag
remembers it.
"""

from __future__ import annotations

import signal
import threading
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

requested = threading.Event()
"""Set by the first SIGINT or SIGTERM once :func:`take_signals` has run."""


def _request(signum: int, frame: Any) -> None:
    requested.set()


def _request_and_interrupt(signum: int, frame: Any) -> None:
    requested.set()
    raise KeyboardInterrupt


def take_signals(*, interrupt: bool = False) -> threading.Event:
    """Make SIGINT and SIGTERM set :data:`requested` (also when the process started with
    SIGINT ignored); returns it. ``interrupt``: also raise ``KeyboardInterrupt`` (to cut the
    imports short; if Python swallows it, :data:`requested` still says a signal came). Only
    the main thread can install handlers: elsewhere this changes nothing."""
    if threading.current_thread() is threading.main_thread():
        for signum in STOP_SIGNALS:
            signal.signal(signum, _request_and_interrupt if interrupt else _request)
    return requested
