"""What every ``gpc-ros bag`` command shares: its parser's arguments and reading its bag.

It holds the parser helpers (a subcommand whose description is its module docstring, the bag
argument, ``--start``/``--end``, ``--json``/``--markdown``), the checks that a bag is a gpc_ros
run and names the topics asked for, the ``--start``/``--end`` sample range and ``load``, the
read with the errors a user can act on. It may import :mod:`gpc_ros.bag.io` and the standard
library; no command module (they import it).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gpc_ros.bag.io import CLOCK, CLOCK_TYPE, BagData, BagError, read_bag


def add_command(subparsers: Any, name: str, help_text: str, doc: str | None) -> Any:
    """Add a ``bag`` subcommand parser whose description is its module docstring."""
    return subparsers.add_parser(
        name,
        help=help_text,
        description=doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def add_bag_argument(parser: argparse.ArgumentParser, *, nargs: str | None = None) -> None:
    parser.add_argument(
        'bag', type=Path, nargs=nargs, help='bag directory (metadata.yaml + .mcap) or .mcap file'
    )


def add_range_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--start', type=float, metavar='SECONDS', help='first sample time kept (sample clock)'
    )
    parser.add_argument(
        '--end', type=float, metavar='SECONDS', help='last sample time kept (sample clock)'
    )


def add_format_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--json', action='store_true', help='print JSON')
    group.add_argument('--markdown', action='store_true', help='print Markdown tables')


def require_stack_bag(data: BagData) -> None:
    """Raise :class:`BagError` unless the bag has a ``/clock`` (rosgraph_msgs/Clock) samples."""
    clock = data.topics.get(CLOCK)
    if clock is None or clock.msgtype != CLOCK_TYPE or data.n_samples == 0:
        found = ', '.join(sorted(data.available or data.topics)) or 'none'
        msg = (
            f'bag {data.path}: not a gpc_ros run (no {CLOCK} samples of {CLOCK_TYPE}; '
            f'topics: {found})'
        )
        raise BagError(msg)


def check_topics(data: BagData, wanted: Sequence[str], *, option: str = '--topics') -> list[str]:
    """The absolute names of ``wanted``; an unknown topic is a :class:`BagError`."""
    names = [t if t.startswith('/') else '/' + t for t in wanted]
    known = data.available or data.topics
    unknown = [t for t in names if t not in known]
    if unknown:
        msg = (
            f'{option}: no topic {", ".join(unknown)} in {data.path} '
            f'(topics: {", ".join(sorted(known))})'
        )
        raise BagError(msg)
    return names


def sample_range(
    n_samples: int, sample_time_s: float, start_s: float | None, end_s: float | None
) -> tuple[int, int]:
    """Samples ``k0 <= k < k1`` with ``start_s <= k Ts <= end_s``; empty is a BagError."""
    for name, value in (('--start', start_s), ('--end', end_s)):
        if value is not None and not math.isfinite(value):
            msg = f'{name}: must be a finite number of seconds, got {value!r}'
            raise BagError(msg)
    ts = sample_time_s if math.isfinite(sample_time_s) and sample_time_s > 0 else 1.0
    k0 = 0 if start_s is None else max(0, math.ceil(start_s / ts - 1e-9))
    k1 = n_samples if end_s is None else min(n_samples, math.floor(end_s / ts + 1e-9) + 1)
    if k1 <= k0:
        msg = (
            f'--start/--end: empty time range [{start_s}, {end_s}] s (the run has samples at '
            f'0..{(n_samples - 1) * ts:g} s, Ts = {ts:g} s)'
        )
        raise BagError(msg)
    return k0, k1


def load(path: Path, topics: Sequence[str] | None = None) -> BagData:
    """Read a bag for a command, with the errors a user can act on."""
    data = read_bag(path, topics=topics)
    require_stack_bag(data)
    return data
