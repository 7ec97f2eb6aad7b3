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

QoS: every topic reliable, volatile, keep last 1000 (:func:`gpc_ros.nodes.qos.lockstep_qos`,
what the stack's nodes subscribe with); ``/diagnostics`` transient local. A subscriber that
must not miss the first messages is waited for: ``--wait-subscribers N`` (every played topic
has N matched readers) and ``--wait-for TOPIC`` (a publisher of TOPIC exists: the estimator
node creates ``/estimator/done`` only once its own handshake is done).

ROS-free: this module plans (:func:`load_plan`); the command (:mod:`gpc_ros.cli.bag_play`) hands
the plan to the player node, :mod:`gpc_ros.nodes.player_node`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from gpc_ros.bag.io import CLOCK, CLOCK_TYPE, BagError, reader_paths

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
                counts[absolute_topic(topic)] = int(count)
            else:
                default = int(count)
        for topic in counts:
            if topics and topic not in topics:
                msg = f'--wait-subscribers: {topic} is not played (played: {sorted(topics)})'
                raise BagError(msg)
        return {t: counts.get(t, default) for t in topics}


def absolute_topic(topic: str) -> str:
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
    wanted = [absolute_topic(t) for t in topics]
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
