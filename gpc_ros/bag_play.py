"""``gpc-ros bag play BAG``: republish recorded topics with their original timing.

So a node (a new estimator, a different controller in open loop, a monitor) can be run against a
recorded run. The messages go out as the raw CDR bytes the bag holds (rclpy publishes
serialized bytes as they are), in bag order, message ``i`` at ``start + (stamp_i - stamp_0) /
rate`` on the wall clock. Per-sample topics keep their lock-step meaning: the ``k``-th message
a subscriber receives on ``/y`` is sample ``k`` (the index the nodes' ``IndexedCollector`` takes
from the publication sequence number), so every played topic gets a publisher of its own that
publishes from sample 0. A node that pairs a topic with an acknowledgement (the estimator takes
``setpoint`` as the sample in the matching ``/scenario/done``) needs that ack played too:
``--topics y u_applied setpoint scenario/done``.

``--clock`` publishes ``/clock``: the recorded ``/clock`` (the run's sample clock ``t Ts``, the
sim time its nodes ran on), or, for a bag without one, the log stamp of each message. Without
``--clock`` a recorded ``/clock`` is played only when ``--topics`` names it.

QoS: every topic reliable, volatile, keep last 1000 (:func:`gpc_ros.nodes.lockstep.lockstep_qos`,
what the stack's nodes subscribe with); ``/diagnostics`` transient local. A subscriber that
must not miss the first messages is waited for: ``--wait-subscribers N`` (every played topic
has N matched readers) and ``--wait-for TOPIC`` (a publisher of TOPIC exists: the estimator
node creates ``/estimator/done`` only once its own handshake is done).

Needs rclpy (the player is :mod:`gpc_ros.nodes.player_node`, imported only here); planning
(:func:`load_plan`) is ROS-free.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from gpc_ros.bag_io import CLOCK, CLOCK_TYPE, BagError, reader_paths

DURABLE_TOPICS = frozenset({'/diagnostics'})
"""Played transient local (what their publishers offer in the stack)."""


@dataclass(frozen=True, slots=True)
class PlayMessage:
    """One message to publish: ``offset_ns`` after the first one (at rate 1)."""

    offset_ns: int
    topic: str
    raw: bytes


@dataclass(frozen=True)
class Plan:
    """What to publish: topic types and the messages in order."""

    bag: Path
    types: dict[str, str]
    messages: list[PlayMessage] = field(default_factory=list)

    @property
    def duration_ns(self) -> int:
        return self.messages[-1].offset_ns if self.messages else 0

    def count(self, topic: str) -> int:
        return sum(1 for m in self.messages if m.topic == topic)


@dataclass(frozen=True)
class PlayOptions:
    """How to play (the command's options)."""

    rate: float = 1.0
    loop: bool = False
    wait_subscribers: tuple[str, ...] = ()
    """``N`` (every played topic) or ``TOPIC:N`` entries: matched readers to wait for."""
    wait_for: tuple[str, ...] = ()
    wait_timeout_s: float = 30.0
    delay_s: float = 0.0
    ack_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            msg = f'--rate: must be a positive number, got {self.rate!r}'
            raise BagError(msg)
        self.subscriber_counts(())  # validates the entries
        for name, value in (('--wait-timeout', self.wait_timeout_s), ('--delay', self.delay_s)):
            if not (math.isfinite(value) and value >= 0):
                msg = f'{name}: must be a number >= 0, got {value!r}'
                raise BagError(msg)

    def subscriber_counts(self, topics: Sequence[str]) -> dict[str, int]:
        """Topic -> readers to wait for, for the played ``topics``."""
        default = 0
        counts: dict[str, int] = {}
        for entry in self.wait_subscribers:
            topic, _, count = entry.rpartition(':')
            if not count.isdigit() or (':' in entry and not topic):
                msg = f'--wait-subscribers: expected N or TOPIC:N (N >= 0), got {entry!r}'
                raise BagError(msg)
            if topic:
                counts[_absolute(topic)] = int(count)
            else:
                default = int(count)
        for topic in counts:
            if topics and topic not in topics:
                msg = f'--wait-subscribers: {topic} is not played (played: {sorted(topics)})'
                raise BagError(msg)
        return {t: counts.get(t, default) for t in topics}


def _absolute(topic: str) -> str:
    return topic if topic.startswith('/') else '/' + topic


def load_plan(bag: str | Path, *, topics: Sequence[str] = (), clock: bool = False) -> Plan:
    """Read the messages to play from a bag (ROS-free).

    Parameters
    ----------
    bag
        Bag directory or ``.mcap`` file.
    topics
        Play only these (relative names are absolute: ``y`` is ``/y``); default every recorded
        topic but ``/clock``.
    clock
        Also publish ``/clock`` (module docstring).

    Raises
    ------
    BagError
        A missing or unreadable bag, an unknown topic, or nothing to play.
    """
    path = Path(bag)
    wanted = [_absolute(t) for t in topics]
    try:
        with AnyReader(
            reader_paths(path), default_typestore=get_typestore(Stores.ROS2_JAZZY)
        ) as reader:
            recorded = {c.topic: c.msgtype for c in reader.connections}
            unknown = [t for t in wanted if t not in recorded]
            if unknown:
                known = sorted(recorded)
                msg = f'--topics: no {", ".join(unknown)} in bag {path} (topics: {known})'
                raise BagError(msg)
            chosen = set(wanted) if wanted else set(recorded) - {CLOCK}
            synthesize = clock and CLOCK not in recorded
            if clock and CLOCK in recorded:
                chosen.add(CLOCK)
            connections = [c for c in reader.connections if c.topic in chosen]
            raw_messages = [
                (int(stamp), connection.topic, bytes(raw))
                for connection, stamp, raw in reader.messages(connections=connections)
            ]
    except BagError:
        raise
    except Exception as exc:  # rosbags raises its own error types for damaged or foreign files
        msg = f'bag {path}: cannot read ({type(exc).__name__}: {exc})'
        raise BagError(msg) from exc
    types = {t: recorded[t] for t in sorted(chosen)}
    if synthesize:
        raw_messages = _with_clock(raw_messages)
        types[CLOCK] = CLOCK_TYPE
    if not raw_messages:
        msg = f'bag {path}: no messages to play on {sorted(chosen) or "any topic"}'
        raise BagError(msg)
    first = raw_messages[0][0]
    messages = [PlayMessage(stamp - first, topic, raw) for stamp, topic, raw in raw_messages]
    return Plan(path, types, messages)


def _with_clock(messages: list[tuple[int, str, bytes]]) -> list[tuple[int, str, bytes]]:
    """Put a ``/clock`` message of the log stamp before the first message of each stamp."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    types = typestore.types
    out: list[tuple[int, str, bytes]] = []
    last: int | None = None
    for stamp, topic, raw in messages:
        if stamp != last:
            sec, nanosec = divmod(stamp, 1_000_000_000)
            msg = types[CLOCK_TYPE](types['builtin_interfaces/msg/Time'](sec, nanosec))
            out.append((stamp, CLOCK, bytes(typestore.serialize_cdr(msg, CLOCK_TYPE))))
            last = stamp
        out.append((stamp, topic, raw))
    return out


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
        wait_for=tuple(_absolute(t) for t in args.wait_for),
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
