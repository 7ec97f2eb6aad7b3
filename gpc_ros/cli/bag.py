"""``gpc-ros bag COMMAND BAG...``: analyse, export, replay and repair recorded runs.

Every command but ``play`` works without rclpy: bags are read with rosbags and mcap only.
Each command is a module defining ``register(subparsers)`` (the ``bag`` group's
subparsers), which adds its parser and sets ``func``; they are listed in ``_BAG_COMMANDS``.
Bag errors the user can fix (:class:`gpc_ros.bag.io.BagError`, a ``ValueError``) print as
``gpc-ros: error: ...`` with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
from typing import Any

# The ``bag`` subcommand modules, in the order shown by ``gpc-ros bag --help``.
_BAG_COMMANDS: tuple[str, ...] = (
    'gpc_ros.bag.info',
    'gpc_ros.bag.report',
    'gpc_ros.bag.plot',
    'gpc_ros.bag.export',
    'gpc_ros.cli.bag_play',
    'gpc_ros.bag.reestimate',
    'gpc_ros.bag.compare',
    'gpc_ros.bag.recover',
)


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        'bag',
        help='analyse, export, replay and repair recorded runs',
        description=__doc__.split('\n\n')[0] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest='bag_command', metavar='BAG_COMMAND', required=True)
    for module_name in _BAG_COMMANDS:
        importlib.import_module(module_name).register(commands)
