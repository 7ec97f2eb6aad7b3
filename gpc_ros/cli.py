"""The ``gpc-ros`` command line: one module per subcommand, registered here.

Each subcommand module defines ``register(subparsers)``, which adds its parser and sets
``func`` (taking the parsed namespace, returning the exit code). Errors the user can fix are
raised as :class:`UsageError` and printed without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# (subcommand module, help) in the order shown by --help.
_SUBCOMMANDS: tuple[str, ...] = (
    'gpc_ros.cli_analyze',
    'gpc_ros.cli_bag',
    'gpc_ros.cli_identify',
    'gpc_ros.cli_param',
    'gpc_ros.cli_run',
)


class UsageError(Exception):
    """A user error: printed as ``gpc-ros: error: ...`` with exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='gpc-ros',
        description='Self-tuning GPC, pole placement and PID for ROS 2 (McIntosh 1988).',
    )
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for module_name in _SUBCOMMANDS:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
    except (UsageError, ValueError) as exc:
        print(f'gpc-ros: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return code


if __name__ == '__main__':
    # Run as ``python -m gpc_ros.cli``: call the copy the subcommands import, so that their
    # UsageError is the one caught.
    from gpc_ros import cli  # noqa: PLW0406  (the module as the subcommands see it)

    sys.exit(cli.main())
