# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The collectors of the lock-step protocol: :class:`IndexedCollector` (per-sample inputs keyed
by their sample index, robust to restarted publishers) and :class:`SampleCollector` (the
responder side: one callback per complete sample).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rclpy.node import Node
from std_msgs.msg import UInt64

from gpc_ros.nodes.qos import (
    LOCKSTEP_DEPTH,
    PLANT_SAMPLE_TOPIC,
    lockstep_qos,
    plant_sample_qos,
    subscribe_with_info,
)


class IndexedCollector:
    """Collect per-sample inputs keyed by their sample index; robust to restarted publishers.

    ``std_msgs`` values carry no stamp, so the index of a message comes from:

    * an **ack** topic (``std_msgs/UInt64``): its ``data`` is the sample index;
    * a **stamped** topic (``topic -> ack``): the k-th message of a publisher's incarnation
      belongs to the sample in the k-th message of its ack topic (paired by the DDS
      publication sequence number; a publisher that restarts begins again at 1);
    * any other topic (the plant's ``y``, ``u_applied``, ``plant/true_model``): the publisher
      publishes once per sample, so the index is ``base + sequence number - 1``. The base is 0
      for a plant that started at sample 0; a restarted plant (its writers begin again at
      sequence number 1) resumes at another sample, which its one :data:`PLANT_SAMPLE_TOPIC`
      message gives (transient local: a node that joins later gets it too). The first
      writers' messages from sequence number 1 on are placed at once; after a restart, or when
      the first message received is not the writer's first (we joined late), they wait for it;
    * a **previous** ack topic (in ``inputs`` and ``previous``): its message for sample t - 1
      counts for sample t (the controller waits for the supervisor's ack of t - 1, whose
      retune applies from u(t)); the first sample taken does not wait for it.

    ``on_sample(t, values)`` fires for the lowest sample with every topic present; samples
    below it that are incomplete are dropped (counted in ``discarded``), as are messages for
    samples already taken. With ``on_sample=None`` samples are taken by hand (:meth:`take`).
    Messages waiting for their index (a base that does not come, for example a node that joins
    a played bag without ``plant/sample``, or an ack whose writer died) are kept up to ``depth``
    per topic; beyond that the oldest are dropped and counted in ``discarded``.
    """

    def __init__(
        self,
        node: Node,
        inputs: Mapping[str, type],
        on_sample: Callable[[int, dict[str, Any]], None] | None = None,
        *,
        stamps: Mapping[str, str] | None = None,
        acks: Sequence[str] = (),
        previous: Sequence[str] = (),
        depth: int = LOCKSTEP_DEPTH,
        on_restart: Callable[[str], None] | None = None,
    ) -> None:
        self.topics = tuple(inputs)
        self.on_restart = on_restart
        """``on_restart(topic)``: a new incarnation of the writer of ``topic`` (its sequence
        numbers began again: the publishing node restarted), called before its first message
        is placed."""
        self.stamps = dict(stamps or {})
        self.previous = frozenset(previous)
        self.acks = frozenset(acks) | frozenset(self.stamps.values()) | self.previous
        self.depth = depth
        self._taken_any = False
        self.on_sample = on_sample
        self.next_sample = 0
        """Samples below this have been taken (or dropped)."""
        self.discarded = 0
        self.latest: dict[str, Any] = {}
        self.arrivals: dict[str, int] = dict.fromkeys(self.topics, 0)
        self.newest: dict[str, int] = {}
        """The highest sample index seen per topic."""
        self.newest_stamp_ns: dict[str, int] = {}
        """The DDS source timestamp (ns since the epoch) of the message that completed that
        entry (the value itself, or for a stamped topic whichever of value and ack came last)."""
        self._stamp_ns = 0
        self._pending: dict[int, dict[str, Any]] = {}
        self._by_seq: dict[str, dict[int, Any]] = {t: {} for t in self.stamps}
        # per stamped topic: two topics stamped by one ack each pair with its messages
        self._ack_seq: dict[str, dict[int, int]] = {t: {} for t in self.stamps}
        self._last_seq: dict[str, int] = {}
        self._incarnation: dict[str, int] = {}
        """Restarts seen per topic's writer (0: the first incarnation received)."""
        self._started = on_sample is not None
        self._plain = tuple(t for t in self.topics if t not in self.stamps and t not in self.acks)
        self.sample_topic = PLANT_SAMPLE_TOPIC if self._plain else ''
        self._gen: dict[str, int] = {}
        """Writer incarnations seen per plain topic and for sample_topic (0: the first)."""
        self._bases: dict[int, int] = {}
        """Sample index of sequence number 1 of the plant's writers, per incarnation."""
        self._unplaced: deque[tuple[str, int, int, Any]] = deque()
        """Plain messages ``(topic, incarnation, seq, value)`` waiting for their base (at most
        ``depth`` per plain topic)."""
        qos = lockstep_qos(depth)
        subscribed = dict(inputs)
        for ack in self.stamps.values():
            subscribed.setdefault(ack, UInt64)
        self._subscriptions = [
            subscribe_with_info(node, msg_type, topic, self._receiver(topic), qos)
            for topic, msg_type in subscribed.items()
        ]
        if self.sample_topic:
            receive = self._receiver(self.sample_topic)
            sample_qos = plant_sample_qos()
            self._subscriptions.append(
                subscribe_with_info(node, UInt64, self.sample_topic, receive, sample_qos)
            )

    def matched_publishers(self, topic: str) -> int:
        """Writers matched to our reader of ``topic`` (0 if we do not read it)."""
        for sub in self._subscriptions:
            if sub.topic_name.rstrip('/').endswith(topic.lstrip('/')):
                return int(sub.get_publisher_count())
        return 0

    def unmatched_inputs(self) -> list[str]:
        """The data topics (not the acks) whose reader has matched no writer yet."""
        return [t for t in self.topics if t not in self.acks and not self.matched_publishers(t)]

    def start(self, on_sample: Callable[[int, dict[str, Any]], None] | None = None) -> None:
        if on_sample is not None:
            self.on_sample = on_sample
        self._started = True
        self.drain()

    def _restart_check(self, topic: str, seq: int) -> bool:
        """True for the first message of a new incarnation (or the first one received).

        A new incarnation's sequence numbers begin again, so the unpaired values and acks of
        the old one can no longer pair: the writer's own are dropped, and so are its partner's
        (the ack writer of a stamped topic, or the stamped writers of an ack) unless the
        partner has restarted to the same incarnation already (one node restarted, and its
        other writer's first message came first: those are new, and pair with this one's).
        """
        last = self._last_seq.get(topic, 0)
        self._last_seq[topic] = seq
        if seq <= last:  # a new incarnation of the publisher
            gen = self._incarnation[topic] = self._incarnation.get(topic, 0) + 1
            for stamped, ack in self.stamps.items():
                if topic not in (stamped, ack):
                    continue
                partner = ack if topic == stamped else stamped
                partner_new = self._incarnation.get(partner, 0) >= gen
                if topic == stamped or not partner_new:
                    self._by_seq[stamped].clear()
                if topic == ack or not partner_new:
                    self._ack_seq[stamped].clear()
            if self.on_restart is not None:
                self.on_restart(topic)
        return seq <= last or last == 0

    def _put_plain(self, topic: str, seq: int, value: Any, first: bool) -> None:
        """A plain message: index ``base + seq - 1`` once its writer's base is known."""
        if first:
            self._gen[topic] = self._gen.get(topic, -1) + 1
        gen = self._gen[topic]
        if gen in self._bases:
            self._put(self._bases[gen] + seq - 1, topic, value)
        elif gen == 0 and seq == 1:
            # the first writers we see, from their first message: a plant from sample 0 (or a
            # bag played back): the index is the sequence number - 1
            self._bases[0] = 0
            self._put(seq - 1, topic, value)
        else:  # a restarted plant, or we joined late: wait for its plant/sample
            if len(self._unplaced) >= self.depth * len(self._plain):
                self._unplaced.popleft()
                self.discarded += 1
            self._unplaced.append((topic, gen, seq, value))

    def _on_sample_index(self, index: int) -> None:
        """A sample_topic message (one per plant incarnation): the base of its writers."""
        topic = self.sample_topic
        gen = self._gen[topic] = self._gen.get(topic, -1) + 1
        self._bases.setdefault(gen, index)
        waiting, self._unplaced = self._unplaced, deque()
        for plain, g, seq, value in waiting:
            if g in self._bases:
                self._put(self._bases[g] + seq - 1, plain, value)
            else:
                self._unplaced.append((plain, g, seq, value))

    def _receiver(self, topic: str) -> Callable[[Any, Any], None]:
        def receive(msg: Any, info: Any) -> None:
            seq = int(info['publication_sequence_number'])
            self._stamp_ns = info['source_timestamp']
            first = self._restart_check(topic, seq)
            value = msg if hasattr(msg, 'layout') else msg.data
            if topic == self.sample_topic and topic not in self.topics:
                self._on_sample_index(int(value))
            elif topic in self._plain:
                self._put_plain(topic, seq, value, first)
            elif topic in self.acks:
                index = int(value) + (topic in self.previous)
                for stamped, ack in self.stamps.items():
                    if ack == topic:
                        if seq in self._by_seq[stamped]:
                            self._put(index, stamped, self._by_seq[stamped].pop(seq))
                        else:
                            self._keep(self._ack_seq[stamped], seq, index)
                if topic in self.topics:
                    self._put(index, topic, value)
            elif topic in self.stamps:
                if seq in self._ack_seq[topic]:
                    self._put(self._ack_seq[topic].pop(seq), topic, value)
                else:
                    self._keep(self._by_seq[topic], seq, value)
            self.drain()

        return receive

    def _keep(self, waiting: dict[int, Any], seq: int, value: Any) -> None:
        """Keep an unpaired stamped value or ack by sequence number; the oldest of more than
        ``depth`` is dropped (its partner is not coming)."""
        if len(waiting) >= self.depth:
            del waiting[next(iter(waiting))]
            self.discarded += 1
        waiting[seq] = value

    def _put(self, index: int, topic: str, value: Any) -> None:
        self.arrivals[topic] = self.arrivals.get(topic, 0) + 1
        self.latest[topic] = value
        if index > self.newest.get(topic, -1):
            self.newest[topic] = index
            self.newest_stamp_ns[topic] = self._stamp_ns
        if index < self.next_sample:
            self.discarded += 1
            return
        self._pending.setdefault(index, {})[topic] = value

    def complete(self, index: int) -> bool:
        have = self._pending.get(index, ())
        if len(have) == len(self.topics):
            return True
        # The first sample taken has no previous sample to wait for.
        return (
            bool(self.previous)
            and not self._taken_any
            and all(t in have for t in self.topics if t not in self.previous)
        )

    def drain(self) -> None:
        """Fire ``on_sample`` for every complete sample, lowest first."""
        while self._started and self.on_sample is not None and self._pending:
            ready = [i for i in self._pending if self.complete(i)]
            if not ready:
                return
            index = min(ready)
            for old in [i for i in self._pending if i < index]:
                self.discarded += len(self._pending.pop(old))
            values = self._pending.pop(index)
            self.next_sample = index + 1
            self._taken_any = True
            self.on_sample(index, values)

    def take(self, index: int) -> tuple[dict[str, Any], list[str]]:
        """Take sample ``index`` as far as it has arrived; later messages for it are dropped.
        Returns ``(values, missing_topics)``."""
        for old in [i for i in self._pending if i < index]:
            self.discarded += len(self._pending.pop(old))
        values = self._pending.pop(index, {})
        self.next_sample = max(self.next_sample, index + 1)
        self._taken_any = True
        return values, [t for t in self.topics if t not in values]


def _data(msg: Any) -> Any:
    return msg.data


class SampleCollector:
    """Collect one message from each input topic per sample and fire when all have one.

    Parameters
    ----------
    node
        The node that subscribes.
    inputs
        Topic name -> message type (any type with a ``data`` field, for example Float64).
    on_sample
        ``on_sample(t, values)`` with ``values[topic] = msg.data``, once per complete sample, in
        order; None to take samples by hand (:meth:`take_partial`, :meth:`take_latest`).
    depth
        QoS depth of the subscriptions.
    """

    def __init__(
        self,
        node: Node,
        inputs: Mapping[str, type],
        on_sample: Callable[[int, dict[str, Any]], None] | None = None,
        *,
        depth: int = LOCKSTEP_DEPTH,
    ) -> None:
        self.topics = tuple(inputs)
        self.on_sample = on_sample
        self.samples = 0
        """Samples taken so far (the index of the next sample)."""
        self.discarded = 0
        """Late messages dropped because their sample had timed out."""
        self._queues: dict[str, deque[Any]] = {topic: deque() for topic in self.topics}
        self._owed: dict[str, int] = dict.fromkeys(self.topics, 0)
        qos = lockstep_qos(depth)
        self._subscriptions = [
            node.create_subscription(msg_type, topic, self._receiver(topic), qos)
            for topic, msg_type in inputs.items()
        ]

    def _receiver(self, topic: str) -> Callable[[Any], None]:
        def receive(msg: Any) -> None:
            if self._owed[topic]:
                self._owed[topic] -= 1
                self.discarded += 1
                return
            self._queues[topic].append(_data(msg))
            if self.on_sample is not None:
                self.drain()

        return receive

    def ready(self) -> bool:
        """True when every topic has a message for the next sample."""
        return all(self._queues.values())

    def drain(self) -> None:
        """Fire ``on_sample`` for every complete sample queued (FIFO)."""
        while self.on_sample is not None and self.ready():
            values = {topic: queue.popleft() for topic, queue in self._queues.items()}
            t = self.samples
            self.samples += 1
            self.on_sample(t, values)

    def take_partial(self) -> tuple[dict[str, Any], list[str]]:
        """Take the next sample as far as it has arrived; the missing topics' late messages will
        be discarded. Returns ``(values, missing_topics)``."""
        values: dict[str, Any] = {}
        missing: list[str] = []
        for topic, queue in self._queues.items():
            if queue:
                values[topic] = queue.popleft()
            else:
                missing.append(topic)
                self._owed[topic] += 1
        self.samples += 1
        return values, missing

    def take_latest(self) -> tuple[dict[str, Any], dict[str, int]]:
        """Real-time use: the newest message per topic and how many arrived since the last
        call (0: missing, >1: the older ones are dropped)."""
        values: dict[str, Any] = {}
        counts: dict[str, int] = {}
        for topic, queue in self._queues.items():
            counts[topic] = len(queue)
            if queue:
                values[topic] = queue[-1]
                queue.clear()
        self.samples += 1
        return values, counts
