"""``gpc-ros bag play BAG``: republish recorded topics with their original timing.

The command of :mod:`gpc_ros.bag.play`: it plans there (ROS-free) and plays through the bag
player node (:mod:`gpc_ros.nodes.player_node`, imported only here: it needs rclpy). Here, not in
``gpc_ros.bag``, so that ``bag`` never imports ``nodes`` (the player node imports the plan).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gpc_ros.bag.io import BagError
from gpc_ros.bag.play import PlayOptions, absolute_topic, load_plan


# -- the command --------------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    """Add ``play`` to the ``gpc-ros bag`` parser."""
    helptext = 'republish recorded topics with their original timing (needs rclpy)'
    parser = subparsers.add_parser('play', help=helptext, description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', type=Path, help='bag directory or .mcap file')
    parser.add_argument(
        '--rate', type=float, default=1.0, help='speed factor (2: twice as fast; default 1)'
    )
    parser.add_argument(
        '--topics', nargs='+', default=[], metavar='TOPIC',
        help='play only these (default: every recorded topic but /clock)',
    )  # fmt: skip
    parser.add_argument(
        '--clock', action='store_true', help='publish /clock from the bag (for use_sim_time)'
    )
    parser.add_argument('--loop', action='store_true', help='start again at the end (Ctrl-C)')
    parser.add_argument(
        '--wait-subscribers', nargs='+', default=[], metavar='N|TOPIC:N',
        help='start once every played topic (or TOPIC) has N matched subscribers',
    )  # fmt: skip
    parser.add_argument(
        '--wait-for', action='append', default=[], metavar='TOPIC',
        help='start once TOPIC has a publisher, e.g. /estimator/done (repeatable)',
    )  # fmt: skip
    parser.add_argument(
        '--wait-timeout', type=float, default=30.0, metavar='S',
        help='give up waiting after S seconds (exit 1; default 30)',
    )  # fmt: skip
    parser.add_argument(
        '--delay', type=float, default=0.0, metavar='S', help='sleep S seconds before playing'
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``gpc-ros bag play``; returns the exit code."""
    options = PlayOptions(
        rate=args.rate,
        loop=args.loop,
        wait_subscribers=tuple(args.wait_subscribers),
        wait_for=tuple(absolute_topic(t) for t in args.wait_for),
        wait_timeout_s=args.wait_timeout,
        delay_s=args.delay,
    )
    plan = load_plan(args.bag, topics=args.topics, clock=args.clock)
    options.subscriber_counts(list(plan.types))
    try:
        from gpc_ros.nodes import player_node  # noqa: PLC0415
    except ImportError as exc:
        msg = f'bag play needs rclpy (pip install .[ros]): {exc}'
        raise BagError(msg) from None
    return player_node.play(plan, options)
