# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Lock-step protocol: one message per topic per sample, consumed in FIFO order.

``std_msgs/Float64`` carries no stamp, so the sample a message belongs to is its position in
the topic's stream: every sample-carrying topic gets exactly one message per sample, on
:func:`lockstep_qos` (reliable, transient local, keep last ``depth``), so nothing is dropped and
a subscriber that matches late still receives the history.

Plant side (:class:`LockstepPlantDriver`), for sample ``t = 0, 1, ...``:

1. publish ``/clock`` = ``t * sample_time_s`` (rosgraph_msgs/Clock);
2. ``publish_outputs(t)``: the node publishes ``y(t)``, ``u_applied(t-1)``, ... ;
3. wait until every input topic (``u``) and every acknowledgement topic (``supervisor/done``,
   std_msgs/UInt64 carrying the sample index) has one message for sample ``t``;
4. ``apply_inputs(t, values)``: the node calls ``plant.step(u(t))``; then ``t += 1``.

If step 3 does not complete within ``timeout_s``, the plant holds the last value of every
missing input, publishes a WARN on ``/diagnostics`` and logs a warning, and goes on; the late
messages of that sample are discarded when they arrive (the FIFO stays aligned). In real-time
mode a wall-clock timer (period ``sample_time_s / realtime_scale``) replaces step 3: at each tick
the plant steps sample ``t`` with the inputs of ``t`` that have arrived (matched to ``t`` as in
lock step, so a miss is a real miss, not a message counted in the wrong period); a missing input
is held, and its message is dropped as late when it comes; both are reported (final statistics:
``held_samples``, the samples stepped with u held, the real misses; ``late_acks``, samples whose
u was on time but an acknowledgement was not; ``held_inputs`` and ``dropped_inputs`` count the
messages).

Responder side (controller, estimator, supervisor): a :class:`SampleCollector` over its input
topics calls back once per complete sample; the node answers with exactly one message per
output topic (and one ``UInt64`` acknowledgement if the plant waits for it).
"""

from __future__ import annotations

import math
import time
from array import array
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import (  # type: ignore[import-untyped]
    DiagnosticArray,
    DiagnosticStatus,
    KeyValue,
)
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64, UInt64

LOCKSTEP_DEPTH = 1000
"""Messages kept per topic: the in-flight samples plus what a late subscriber may replay."""

MODES = ('lockstep', 'realtime')

PLANT_SAMPLE_TOPIC = 'plant/sample'
"""UInt64, data = t0: published once by each plant incarnation, with its first sample t0
(sequence number 1 of its other writers), transient local, so a node that joins later gets it
too: the index base of the plant's unstamped topics (see :class:`IndexedCollector`)."""


def plant_sample_qos() -> QoSProfile:
    """:data:`PLANT_SAMPLE_TOPIC`'s QoS: reliable, transient local, the last message only."""
    return lockstep_qos(1, durable=True)


def lockstep_qos(depth: int = LOCKSTEP_DEPTH, *, durable: bool = False) -> QoSProfile:
    """Reliable, keep-last ``depth``, volatile: the QoS of every per-sample topic.

    Volatile, so a node restarted mid-run gets only new samples (no replay of up to ``depth``
    old ones); the plant's start-up handshake (``wait_for_subscribers``) makes sure nobody
    misses sample 0. ``durable=True`` gives transient local (``/diagnostics``).
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE,
    )


def diagnostics_qos() -> QoSProfile:
    """``/diagnostics``: transient local, so a late observer still sees the final statistics."""
    return lockstep_qos(100, durable=True)


def subscribe_with_info(
    node: Node,
    msg_type: type,
    topic: str,
    callback: Callable[[Any, Any], None],
    qos: QoSProfile,
) -> Any:
    """``node.create_subscription`` of a ``callback(msg, info)`` (``info``: the message info
    dict, ``publication_sequence_number``, ``source_timestamp``, ...), under any executor.

    rclpy's Python executors call ``callback(msg, info)``; its ``EventsExecutor`` (rclpy 7.1.6)
    passes the ``(msg, info)`` tuple as one argument. The wrapper takes both forms.
    """

    def receive(*args: Any) -> None:
        msg, info = args if len(args) == 2 else args[0]
        callback(msg, info)

    sub = node.create_subscription(msg_type, topic, receive, qos)
    # receive(*args) also binds a single argument, which would make rclpy pass the message only.
    sub._callback_type = Subscription.CallbackType.WithMessageInfo
    return sub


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


def validate_topics(name: str, topics: Sequence[str]) -> None:
    """A ValueError naming ``name`` unless every topic name is non-empty without spaces."""
    for topic in topics:
        if not topic or ' ' in topic:
            msg = f'{name}: topic names must be non-empty without spaces, got {topic!r}'
            raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class LockstepConfig:
    """Settings of the plant-side driver, declared as ``lockstep.*`` parameters."""

    mode: str = field(
        default='lockstep',
        metadata={
            'doc': 'lockstep: wait for the inputs of every sample; realtime: wall clock',
            'read_only': True,
        },
    )
    sample_time_s: float = field(
        default=1.0, metadata={'doc': 'sample time Ts; /clock = t Ts', 'read_only': True}
    )
    input_topics: tuple[str, ...] = field(
        default=('u',), metadata={'doc': 'Float64 inputs, one per sample', 'read_only': True}
    )
    ack_topics: tuple[str, ...] = field(
        default=(),
        metadata={
            'doc': 'UInt64 acknowledgements (data = sample index) to wait for',
            'read_only': True,
        },
    )
    timeout_s: float = field(
        default=5.0, metadata={'doc': 'wall-clock wait for one sample before holding u'}
    )
    realtime_scale: float = field(
        default=1.0,
        metadata={'doc': 'realtime mode: samples run this much faster than Ts', 'read_only': True},
    )
    max_samples: int = field(
        default=0,
        metadata={
            'doc': 'stop after this many samples (0 .. max_samples - 1; 0: run until stopped)'
        },
    )
    wait_for_nodes: tuple[str, ...] = field(
        default=(),
        metadata={'doc': 'node names that must be up before sample 0', 'read_only': True},
    )
    wait_for_subscribers: tuple[str, ...] = field(
        default=(),
        metadata={
            'doc': "'topic:count': wait until topic has count subscribers before sample 0",
            'read_only': True,
        },
    )
    wait_for_publishers: tuple[str, ...] = field(
        default=(),
        metadata={
            'doc': 'topics that need a publisher before sample 0: the acks of nodes the plant '
            'does not wait for per sample (their ack writer exists once they are ready)',
            'read_only': True,
        },
    )
    startup_timeout_s: float = field(
        default=30.0, metadata={'doc': 'give up waiting for nodes/inputs after this'}
    )
    credit_timeout_s: float = field(
        default=0.0,
        metadata={
            'doc': "give up waiting for the recorder's credit after this (0: startup_timeout_s)"
        },
    )
    publish_clock: bool = field(
        default=True, metadata={'doc': 'publish /clock (sim time t Ts)', 'read_only': True}
    )
    input_stamps: tuple[str, ...] = field(
        default=(),
        metadata={
            'doc': "'input:ack' pairs: the input's sample index comes from that ack topic "
            '(a restarted publisher is then aligned again)',
            'read_only': True,
        },
    )
    credit_topic: str = field(
        default='',
        metadata={
            'doc': "UInt64 topic of the last sample a recorder has written (flow control); '' off",
            'read_only': True,
        },
    )
    max_ahead: int = field(
        default=200,
        metadata={'doc': 'samples the plant may run ahead of credit_topic', 'range': (1, 900)},
    )
    settle_s: float = field(
        default=1.0,
        metadata={'doc': 'wait this long after the peers are up before sample 0'},
    )

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            msg = f'mode: must be one of {", ".join(MODES)}, got {self.mode!r}'
            raise ValueError(msg)
        for name in ('sample_time_s', 'timeout_s', 'realtime_scale', 'startup_timeout_s'):
            value = getattr(self, name)
            if not value > 0.0 or value == float('inf'):
                msg = f'{name}: must be positive and finite, got {value!r}'
                raise ValueError(msg)
        if self.max_samples < 0:
            msg = f'max_samples: must be >= 0, got {self.max_samples!r}'
            raise ValueError(msg)
        if not self.input_topics:
            msg = 'input_topics: the plant needs at least one input topic, got ()'
            raise ValueError(msg)
        validate_topics('input_topics', self.input_topics)
        validate_topics('ack_topics', self.ack_topics)
        for entry in self.input_stamps:
            topic, _, ack = entry.partition(':')
            if topic not in self.input_topics or not ack:
                msg = f"input_stamps: entries are 'input:ack' for an input topic, got {entry!r}"
                raise ValueError(msg)
        if not (math.isfinite(self.credit_timeout_s) and self.credit_timeout_s >= 0.0):
            msg = f'credit_timeout_s: must be finite and >= 0, got {self.credit_timeout_s!r}'
            raise ValueError(msg)
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0.0):
            msg = f'settle_s: must be finite and >= 0, got {self.settle_s!r}'
            raise ValueError(msg)
        for entry in self.wait_for_subscribers:
            topic, _, count = entry.rpartition(':')
            if not topic or not count.isdigit():
                msg = f"wait_for_subscribers: entries are 'topic:count', got {entry!r}"
                raise ValueError(msg)

    def credit_wait_s(self) -> float:
        """How long the plant waits for the recorder's credit before it goes on."""
        return self.credit_timeout_s or self.startup_timeout_s

    def stamp_map(self) -> dict[str, str]:
        """``input_stamps`` as input topic -> ack topic."""
        return dict(entry.partition(':')[::2] for entry in self.input_stamps)

    def subscriber_counts(self) -> dict[str, int]:
        """``wait_for_subscribers`` as topic -> required count."""
        return {
            entry.rpartition(':')[0]: int(entry.rpartition(':')[2])
            for entry in self.wait_for_subscribers
        }


@dataclass(slots=True)
class LockstepStats:
    """What the driver counted; published in the final diagnostics."""

    samples: int = 0
    timeouts: int = 0
    """Samples stepped with an input or acknowledgement missing."""
    held_inputs: int = 0
    """Inputs and acknowledgements missing at their step (each counted)."""
    dropped_inputs: int = 0
    """Messages that came after their sample was stepped (dropped as late)."""
    held_samples: int = 0
    """Samples stepped with an input (``input_topics``: u) held: the real misses."""
    late_acks: int = 0
    """Samples stepped with u on time but an acknowledgement missing (its node's effect, a
    supervisor's retune, lands a sample late)."""
    ack_mismatches: int = 0
    started_at: float = 0.0
    finished_at: float = 0.0

    def samples_per_s(self) -> float:
        elapsed = (self.finished_at or time.monotonic()) - self.started_at
        return self.samples / elapsed if elapsed > 0 else 0.0


class LockstepPlantDriver:
    """Drive a plant node through the lock-step (or real-time) protocol.

    Parameters
    ----------
    node
        The plant node.
    config
        The protocol settings.
    publish_outputs
        ``publish_outputs(t)`` publishes exactly one message per output topic for sample ``t``.
    apply_inputs
        ``apply_inputs(t, inputs)`` with ``inputs[topic]`` the value of every input topic for
        sample ``t`` (held values after a timeout); the node steps the plant here.
    initial_inputs
        Held values used before a topic has ever arrived (default 0.0).
    """

    def __init__(
        self,
        node: Node,
        config: LockstepConfig,
        *,
        publish_outputs: Callable[[int], None],
        apply_inputs: Callable[[int, Mapping[str, float]], None],
        initial_inputs: Mapping[str, float] | None = None,
    ) -> None:
        self.node = node
        self.config = config
        self.publish_outputs = publish_outputs
        self.apply_inputs = apply_inputs
        self.sample = -1
        """The sample whose outputs were published last (-1 before the start)."""
        self.stats = LockstepStats()
        self.finished: Future = Future()
        self.held: dict[str, float] = dict.fromkeys(config.input_topics, 0.0)
        self.held.update(initial_inputs or {})
        inputs: dict[str, type] = dict.fromkeys(config.input_topics, Float64)
        stamps = config.stamp_map()
        acks = tuple(dict.fromkeys((*config.ack_topics, *stamps.values())))
        inputs.update(dict.fromkeys(acks, UInt64))
        # Samples are taken only once sample 0 is out (on_sample is set at the start).
        self.collector = IndexedCollector(node, inputs, None, stamps=stamps, acks=acks)
        qos = lockstep_qos()
        self._clock_pub = node.create_publisher(ClockMsg, '/clock', qos)
        self._diag_pub = node.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())
        self.credit = -1
        """The last sample the recorder reported written (credit_topic)."""
        self.credit_lost = False
        """True after a credit wait gave up (the recorder is gone or stuck): the plant runs
        without flow control until the credit moves again."""
        self._waiting_credit: int | None = None
        self._draining: int | None = None
        """The last sample, published, while the end waits for the recorder's credit."""
        self._drain_timer: Any = None
        self._credit_since = 0.0
        self._started_unix = 0.0
        if config.credit_topic:
            node.create_subscription(UInt64, config.credit_topic, self._on_credit, qos)
        self._peers_since: float | None = None
        self._discarded_seen = 0
        self.publishers: dict[str, Any] = {'/clock': self._clock_pub}
        """The plant's per-sample writers by topic (the node adds its own) for the handshake."""
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._published_at = 0.0
        self._created_at = time.monotonic()
        self._startup_timer = node.create_timer(0.02, self._try_start, clock=self._steady)
        self._tick_timer: Any = None
        self._last_warn = 0.0
        self.extra_stats: dict[str, str] = {}
        """Node-specific counters added to the final statistics (``/diagnostics``)."""

    # -- start-up ---------------------------------------------------------------------------
    def _missing_peers(self) -> list[str]:
        names = {
            (ns.rstrip('/') + '/' + name) for name, ns in self.node.get_node_names_and_namespaces()
        }
        missing = [n for n in self.config.wait_for_nodes if '/' + n.lstrip('/') not in names]
        for topic in self.collector.topics:
            if self.collector.matched_publishers(topic) == 0:
                missing.append(f'a publisher of {topic}')
        for topic in self.config.wait_for_publishers:
            if self.node.count_publishers(topic) == 0:
                missing.append(f'a publisher of {topic}')
        for topic, count in self.config.subscriber_counts().items():
            # Our own writers: matched readers (what delivery needs); others: the graph.
            own = self.publishers.get(topic)
            have = own.get_subscription_count() if own else self.node.count_subscribers(topic)
            if have < count:
                missing.append(f'{count} subscribers of {topic}')
        return missing

    def _try_start(self) -> None:
        missing = self._missing_peers()
        if missing:
            self._peers_since = None
            waited = time.monotonic() - self._created_at
            if waited > self.config.startup_timeout_s:
                self._startup_timer.cancel()
                msg = f'gave up after {waited:.1f} s waiting for {", ".join(missing)}'
                self.node.get_logger().error(msg)
                self._report(DiagnosticStatus.ERROR, msg, {})
                self.finished.set_exception(TimeoutError(msg))
            return
        if self._peers_since is None:
            self._peers_since = time.monotonic()
        if time.monotonic() - self._peers_since < self.config.settle_s:
            return
        self._startup_timer.cancel()
        self.stats.started_at = time.monotonic()
        self._started_unix = time.time()  # reported at the end: when sample 0 went out
        self._publish(0)
        if self.config.mode == 'realtime':
            period = self.config.sample_time_s / self.config.realtime_scale
            self._tick_timer = self.node.create_timer(period, self._on_tick, clock=self._steady)
        else:
            period = min(self.config.timeout_s / 4.0, 0.05)
            self._tick_timer = self.node.create_timer(
                period, self._check_timeout, clock=self._steady
            )
            self.collector.start(self._on_sample)

    # -- one sample -------------------------------------------------------------------------
    def _publish(self, t: int) -> None:
        self.sample = t
        if self.config.publish_clock:
            ns = round(t * self.config.sample_time_s * 1e9)
            clock = ClockMsg()
            clock.clock.sec, clock.clock.nanosec = divmod(ns, 1_000_000_000)
            self._clock_pub.publish(clock)
        self.publish_outputs(t)
        self._published_at = time.monotonic()

    def _drain(self, t: int) -> None:
        """The last sample is out: report the end once the recorder has written it.

        Without this a lagging recorder (up to ``max_ahead`` samples behind) would be stopped
        with samples still in its queue. Waits at most ``credit_timeout_s`` (or
        ``startup_timeout_s``).
        """
        self.stats.finished_at = time.monotonic()
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        if not self.config.credit_topic or self.credit >= t or self.credit_lost:
            self._finish()
            return
        self._draining = t
        self._credit_since = time.monotonic()
        self._drain_timer = self.node.create_timer(0.05, self._check_drain, clock=self._steady)

    def _check_drain(self) -> None:
        if self.finished.done():
            self._drain_timer.cancel()
            return
        waited = time.monotonic() - self._credit_since
        if self.credit >= self.sample or waited > self.config.credit_wait_s():
            if self.credit < self.sample:
                self._warn(
                    f'finished, but {self.config.credit_topic} reports only sample '
                    f'{self.credit} of {self.sample} written after {waited:.3f} s'
                )
            self._drain_timer.cancel()
            self._finish()

    def _advance(self, values: Mapping[str, Any], missing: Sequence[str]) -> None:
        t = self.sample
        inputs = {
            topic: float(values[topic]) for topic in self.config.input_topics if topic in values
        }
        self.held.update(inputs)
        if missing:
            self.stats.held_inputs += len(missing)
            if any(topic in self.config.input_topics for topic in missing):
                self.stats.held_samples += 1
            else:
                self.stats.late_acks += 1
        self.apply_inputs(t, dict(self.held))
        self.stats.samples = t + 1
        self._next(t + 1)

    def _next(self, t: int) -> None:
        """Publish sample ``t`` unless the recorder is more than ``max_ahead`` samples behind
        (and has not been given up on: see :meth:`_check_timeout`), or the run is over.

        A run of ``max_samples`` samples is samples 0 .. max_samples - 1, as in process: the
        plant steps with the input of the last one and ends without publishing the sample
        after it (which no controller input and no scenario setpoint belongs to)."""
        if self.config.max_samples and t >= self.config.max_samples:
            self._drain(t - 1)
            return
        if (
            self.config.credit_topic
            and not self.credit_lost
            and t - self.credit > self.config.max_ahead
        ):
            if self._waiting_credit is None:
                self._credit_since = time.monotonic()
            self._waiting_credit = t
            return
        self._waiting_credit = None
        self._publish(t)

    def _on_credit(self, msg: UInt64) -> None:
        if self.credit_lost and int(msg.data) > self.credit:
            self.credit_lost = False
            self._warn(f'{self.config.credit_topic} moves again (sample {int(msg.data)})')
        self.credit = max(self.credit, int(msg.data))
        if self._draining is not None:
            self._check_drain()
            return
        waiting = self._waiting_credit
        if (
            waiting is not None
            and not self.finished.done()
            and waiting - self.credit <= self.config.max_ahead
        ):
            self._next(waiting)

    def _on_sample(self, index: int, values: dict[str, Any]) -> None:
        if self._running() and index == self.sample and self._waiting_credit is None:
            self._advance(values, ())

    def _running(self) -> bool:
        return self._draining is None and not self.finished.done()

    def _check_timeout(self) -> None:
        if not self._running():
            return
        blocked = self._waiting_credit
        if blocked is not None:
            waited = time.monotonic() - self._credit_since
            if waited > self.config.credit_wait_s():  # a recorder may lag: wait long
                self._warn(
                    f'sample {blocked}: no credit from {self.config.credit_topic} '
                    f'after {waited:.3f} s (recorder at {self.credit}); going on without '
                    'flow control until it moves again',
                    {'sample': str(blocked), 'credit': str(self.credit)},
                )
                self.credit_lost = True
                self._waiting_credit = None
                self._publish(blocked)
            return
        waited = time.monotonic() - self._published_at
        if waited <= self.config.timeout_s:
            return
        values, missing = self.collector.take(self.sample)
        self.stats.timeouts += 1
        held = {topic: self.held[topic] for topic in missing if topic in self.held}
        msg = f'sample {self.sample}: no {", ".join(missing)} after {waited:.3f} s; holding {held}'
        self._warn(msg, {'sample': str(self.sample), 'missing': ','.join(missing)})
        self._advance(values, missing)
        self.collector.drain()

    def _on_tick(self) -> None:
        """Real time: step sample ``t`` with its inputs as far as they have arrived (matched to
        ``t`` as in lock step); a missing one is held, and its message, when it comes, is
        dropped as late. Both are reported."""
        if not self._running() or self._waiting_credit is not None:
            return  # blocked on the recorder's credit: the sample is stepped already
        t = self.sample
        late = self.collector.discarded - self._discarded_seen  # since the last tick
        values, missing = self.collector.take(t)
        self._discarded_seen = self.collector.discarded
        self.stats.dropped_inputs += late
        if missing or late:
            self.stats.timeouts += bool(missing)
            self._warn(
                f'sample {t}: late/missing {", ".join(missing) or "none"}, '
                f'{late} late message(s) of earlier samples dropped',
                {'sample': str(t), 'missing': ','.join(missing), 'dropped': str(late)},
            )
        self._advance(values, missing)

    # -- reporting --------------------------------------------------------------------------
    def _warn(self, msg: str, values: Mapping[str, str] | None = None) -> None:
        self._report(DiagnosticStatus.WARN, msg, values or {})
        now = time.monotonic()
        if now - self._last_warn > 1.0:  # a throttled log; the diagnostics carry every event
            self._last_warn = now
            self.node.get_logger().warning(msg)

    def report(
        self, level: bytes, msg: str, values: Mapping[str, str], *, name: str = 'lockstep'
    ) -> None:
        """Publish one status on ``/diagnostics`` (``'<node>: <name>'``, stamped now)."""
        self._report(level, msg, values, name=name)

    def _report(
        self, level: bytes, msg: str, values: Mapping[str, str], *, name: str = 'lockstep'
    ) -> None:
        status = DiagnosticStatus(
            level=level,
            name=f'{self.node.get_fully_qualified_name()}: {name}',
            message=msg,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self._diag_pub.publish(array)

    def _finish(self) -> None:
        if self.finished.done():
            return
        if not self.stats.finished_at:
            self.stats.finished_at = time.monotonic()
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        stats = self.stats
        rate = stats.samples_per_s()
        msg = f'finished {stats.samples} samples, {rate:.1f} samples/s'
        self._report(
            DiagnosticStatus.OK,
            msg,
            {
                'samples': str(stats.samples),
                'samples_per_s': repr(rate),
                'timeouts': str(stats.timeouts),
                'held_inputs': str(stats.held_inputs),
                'dropped_inputs': str(stats.dropped_inputs),
                'held_samples': str(stats.held_samples),
                'late_acks': str(stats.late_acks),
                'ack_mismatches': str(stats.ack_mismatches),
                'started_unix': repr(self._started_unix),
                'discarded': str(self.collector.discarded),
                **self.extra_stats,
            },
        )
        self.node.get_logger().info(msg)
        self.finished.set_result(stats)


def create_sample_publisher(node: Node, msg_type: type, topic: str) -> Any:
    """A publisher with :func:`lockstep_qos`, for topics that carry one message per sample."""
    return node.create_publisher(msg_type, topic, lockstep_qos())


_LAYOUTS: dict[tuple[tuple[str, int], ...], Any] = {}
"""float_array's layouts by ``((label, size), ...)``: built once, shared by the messages (a
message is serialized at publish; nobody changes a published layout)."""


def float_array(parts: Sequence[tuple[str, Sequence[float]]]) -> Any:
    """A ``Float64MultiArray`` of labelled parts: one dimension per part (label, size), the
    data concatenated in order."""
    from std_msgs.msg import (  # noqa: PLC0415
        Float64MultiArray,
        MultiArrayDimension,
        MultiArrayLayout,
    )

    data = array('d')
    for _, values in parts:
        data.extend(map(float, values))
    key = tuple((label, len(values)) for label, values in parts)
    layout = _LAYOUTS.get(key)
    if layout is None:
        layout = MultiArrayLayout(
            dim=[MultiArrayDimension(label=label, size=size, stride=1) for label, size in key]
        )
        if len(_LAYOUTS) < 256:  # a handful per node; bounded in any case
            _LAYOUTS[key] = layout
    msg = Float64MultiArray()
    msg.layout = layout
    msg.data = data
    return msg


def array_parts(msg: Any) -> dict[str, list[float]]:
    """The labelled parts of a :func:`float_array` message."""
    data = list(msg.data)
    parts: dict[str, list[float]] = {}
    offset = 0
    for dim in msg.layout.dim:
        parts[dim.label] = data[offset : offset + dim.size]
        offset += dim.size
    return parts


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
