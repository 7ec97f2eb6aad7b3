"""The console scripts of the node executables (``setup.py``): the stop signals are taken over
first (:func:`gpc_ros.nodes.stop.take_signals`), then the node module is imported and run.

A SIGINT during the node module's imports ends them (exit code 0, no traceback); if Python
swallowed the ``KeyboardInterrupt`` on the way, the node still stops as soon as it can
(:func:`gpc_ros.nodes.common.run_node` returns before ``rclpy.init``).
"""

from __future__ import annotations

import importlib

from gpc_ros.nodes.stop import take_signals


def _main(name: str) -> int:
    requested = take_signals(interrupt=True)
    try:
        module = importlib.import_module(f'gpc_ros.nodes.{name}_node')
    except BaseException:
        # a stop signal cut the imports short (a KeyboardInterrupt, or the ImportError of an
        # extension module whose initialisation it interrupted): stopped, not failed
        if requested.is_set():
            return 0
        raise
    return int(module.main())


def plant() -> int:
    return _main('plant')


def estimator() -> int:
    return _main('estimator')


def controller() -> int:
    return _main('controller')


def supervisor() -> int:
    return _main('supervisor')


def scenario() -> int:
    return _main('scenario')


def recorder() -> int:
    return _main('recorder')


def relay() -> int:
    return _main('relay')
