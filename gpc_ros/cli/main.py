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

# Subcommand name -> its module, in the order shown by --help.
_SUBCOMMANDS: dict[str, str] = {
    'analyze': 'gpc_ros.cli.analyze',
    'bag': 'gpc_ros.cli.bag',
    'identify': 'gpc_ros.cli.identify',
    'param': 'gpc_ros.cli.param',
    'run': 'gpc_ros.cli.run',
    'study': 'gpc_ros.cli.study',
}


class UsageError(Exception):
    """A user error: printed as ``gpc-ros: error: ...`` with exit code 2."""


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``gpc-ros`` parser; with ``command`` (a subcommand name) only that subcommand is
    registered, so only its module is imported (``gpc-ros run`` then does not load the SciPy
    that ``analyze`` and ``identify`` need: 0.6 s of the time to the first sample)."""
    parser = argparse.ArgumentParser(
        prog='gpc-ros',
        description='Self-tuning GPC, pole placement and PID for ROS 2 (McIntosh 1988).',
    )
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name, module_name in _SUBCOMMANDS.items():
        if command is None or name == command:
            importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    command = words[0] if words and words[0] in _SUBCOMMANDS else None
    args = build_parser(command).parse_args(words)
    try:
        code: int = args.func(args)
    except (UsageError, ValueError) as exc:
        print(f'gpc-ros: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return code


if __name__ == '__main__':
    # Run as ``python -m gpc_ros.cli.main``: call the copy the subcommands import, so that their
    # UsageError is the one caught.
    from gpc_ros.cli import main as cli  # noqa: PLW0406  (the module as the subcommands see it)

    sys.exit(cli.main())
