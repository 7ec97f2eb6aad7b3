# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The start-up handshake of a responder: :class:`HandshakeConfig` (``handshake.*``) and
:class:`ReadyGate`, which calls the responder's ``on_ready`` (where it creates its
acknowledgement publisher) only once its writers are matched to their readers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rclpy.node import Node


@dataclass(frozen=True, slots=True)
class HandshakeConfig:
    """A responder's start-up handshake, declared as ``handshake.*`` parameters."""

    subscribers: tuple[str, ...] = field(
        default=(),
        metadata={
            'doc': "'topic:count': the node acknowledges samples only once its writer of topic "
            'is matched to count readers (nobody misses sample 0)',
            'read_only': True,
        },
    )

    def __post_init__(self) -> None:
        for entry in self.subscribers:
            topic, _, count = entry.rpartition(':')
            if not topic or not count.isdigit():
                msg = f"subscribers: entries are 'topic:count', got {entry!r}"
                raise ValueError(msg)

    def counts(self) -> dict[str, int]:
        return {e.rpartition(':')[0]: int(e.rpartition(':')[2]) for e in self.subscribers}


class ReadyGate:
    """Call ``on_ready`` once every writer in ``publishers`` has its ``counts`` of readers and
    every reader of the node has matched a writer (``unmatched``).

    A responder creates its ack publisher in ``on_ready``: the plant waits for a publisher of
    every ack topic, so the run starts only when every writer is matched to its readers, and
    every reader to its writer. Both sides count: DDS matches a pair on each side on its own,
    and a volatile reader that matches a writer only after the writer's first message does not
    get that message, although the writer counted the reader as matched when it sent it (seen
    as a scenario that missed ``/clock`` of sample 0).

    ``unmatched`` returns the topics the node reads that have no matched writer yet (the
    data topics, whose writers exist from their node's start, not the acks, which are created
    by each node's own gate).
    """

    def __init__(
        self,
        node: Node,
        counts: Mapping[str, int],
        publishers: Mapping[str, Any],
        on_ready: Callable[[], None],
        *,
        unmatched: Callable[[], Sequence[str]] = tuple,
    ) -> None:
        self.node = node
        self.counts = dict(counts)
        self.publishers = publishers
        self.on_ready = on_ready
        self.unmatched = unmatched
        self._timer = node.create_timer(0.02, self._check)

    def _check(self) -> None:
        if self.unmatched():
            return
        for topic, count in self.counts.items():
            pub = self.publishers.get(topic)
            have = pub.get_subscription_count() if pub else self.node.count_subscribers(topic)
            if have < count:
                return
        self._timer.cancel()
        self.on_ready()
