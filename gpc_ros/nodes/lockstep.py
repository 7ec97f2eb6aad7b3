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
the newest message of each topic is used (latest-value semantics); missing inputs are held, extra
(late) ones dropped, both reported.

Responder side (controller, estimator, supervisor): a :class:`SampleCollector` over its input
topics calls back once per complete sample; the node answers with exactly one message per
output topic (and one ``UInt64`` acknowledgement if the plant waits for it).
"""

from __future__ import annotations

import time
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
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64, UInt64

LOCKSTEP_DEPTH = 1000
"""Messages kept per topic: the in-flight samples plus what a late subscriber may replay."""

MODES = ('lockstep', 'realtime')


def lockstep_qos(depth: int = LOCKSTEP_DEPTH) -> QoSProfile:
    """Reliable, transient-local, keep-last ``depth``: the QoS of every per-sample topic."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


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


def _validate_topics(name: str, topics: Sequence[str]) -> None:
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
        default=0, metadata={'doc': 'stop after this many plant steps (0: run until stopped)'}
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
    startup_timeout_s: float = field(
        default=30.0, metadata={'doc': 'give up waiting for nodes/inputs after this'}
    )
    publish_clock: bool = field(
        default=True, metadata={'doc': 'publish /clock (sim time t Ts)', 'read_only': True}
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
        _validate_topics('input_topics', self.input_topics)
        _validate_topics('ack_topics', self.ack_topics)
        for entry in self.wait_for_subscribers:
            topic, _, count = entry.rpartition(':')
            if not topic or not count.isdigit():
                msg = f"wait_for_subscribers: entries are 'topic:count', got {entry!r}"
                raise ValueError(msg)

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
    held_inputs: int = 0
    dropped_inputs: int = 0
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
        inputs.update(dict.fromkeys(config.ack_topics, UInt64))
        # Samples are taken only once sample 0 is out (on_sample is set at the start).
        self.collector = SampleCollector(node, inputs, None)
        qos = lockstep_qos()
        self._clock_pub = node.create_publisher(ClockMsg, '/clock', qos)
        # Transient local: a late observer still sees the last reports (the final statistics).
        self._diag_pub = node.create_publisher(DiagnosticArray, '/diagnostics', lockstep_qos(100))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._published_at = 0.0
        self._created_at = time.monotonic()
        self._startup_timer = node.create_timer(0.02, self._try_start, clock=self._steady)
        self._tick_timer: Any = None
        self._last_warn = 0.0

    # -- start-up ---------------------------------------------------------------------------
    def _missing_peers(self) -> list[str]:
        names = {
            (ns.rstrip('/') + '/' + name) for name, ns in self.node.get_node_names_and_namespaces()
        }
        missing = [n for n in self.config.wait_for_nodes if '/' + n.lstrip('/') not in names]
        for topic in self.collector.topics:
            if self.node.count_publishers(topic) == 0:
                missing.append(f'a publisher of {topic}')
        for topic, count in self.config.subscriber_counts().items():
            if self.node.count_subscribers(topic) < count:
                missing.append(f'{count} subscribers of {topic}')
        return missing

    def _try_start(self) -> None:
        missing = self._missing_peers()
        if missing:
            waited = time.monotonic() - self._created_at
            if waited > self.config.startup_timeout_s:
                self._startup_timer.cancel()
                msg = f'gave up after {waited:.1f} s waiting for {", ".join(missing)}'
                self.node.get_logger().error(msg)
                self._report(DiagnosticStatus.ERROR, msg, {})
                self.finished.set_exception(TimeoutError(msg))
            return
        self._startup_timer.cancel()
        self.stats.started_at = time.monotonic()
        self._publish(0)
        if self.config.mode == 'realtime':
            period = self.config.sample_time_s / self.config.realtime_scale
            self._tick_timer = self.node.create_timer(period, self._on_tick, clock=self._steady)
        else:
            period = min(self.config.timeout_s / 4.0, 0.05)
            self._tick_timer = self.node.create_timer(
                period, self._check_timeout, clock=self._steady
            )
            self.collector.on_sample = self._on_sample
            self.collector.drain()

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
        if self.config.max_samples and t >= self.config.max_samples:
            self._finish()

    def _advance(self, values: Mapping[str, Any], missing: Sequence[str]) -> None:
        t = self.sample
        for topic in self.config.ack_topics:
            if topic in values and int(values[topic]) != t:
                self.stats.ack_mismatches += 1
                self._warn(f'sample {t}: {topic} acknowledged sample {values[topic]}')
        inputs = {
            topic: float(values[topic]) for topic in self.config.input_topics if topic in values
        }
        self.held.update(inputs)
        if missing:
            self.stats.held_inputs += len(missing)
        self.apply_inputs(t, dict(self.held))
        self.stats.samples = t + 1
        self._publish(t + 1)

    def _on_sample(self, index: int, values: dict[str, Any]) -> None:
        if not self.finished.done():
            self._advance(values, ())

    def _check_timeout(self) -> None:
        if self.finished.done():
            return
        waited = time.monotonic() - self._published_at
        if waited <= self.config.timeout_s:
            return
        values, missing = self.collector.take_partial()
        self.stats.timeouts += 1
        held = {topic: self.held[topic] for topic in missing if topic in self.held}
        msg = f'sample {self.sample}: no {", ".join(missing)} after {waited:.3f} s; holding {held}'
        self._warn(msg, {'sample': str(self.sample), 'missing': ','.join(missing)})
        self._advance(values, missing)
        self.collector.drain()

    def _on_tick(self) -> None:
        if self.finished.done():
            return
        values, counts = self.collector.take_latest()
        missing = [topic for topic, n in counts.items() if n == 0]
        extra = sum(n - 1 for n in counts.values() if n > 1)
        self.stats.dropped_inputs += extra
        if missing or extra:
            self.stats.timeouts += bool(missing)
            self._warn(
                f'sample {self.sample}: late/missing {", ".join(missing) or "none"}, '
                f'{extra} extra dropped',
                {'sample': str(self.sample), 'missing': ','.join(missing), 'dropped': str(extra)},
            )
        self._advance(values, missing)

    # -- reporting --------------------------------------------------------------------------
    def _warn(self, msg: str, values: Mapping[str, str] | None = None) -> None:
        self._report(DiagnosticStatus.WARN, msg, values or {})
        now = time.monotonic()
        if now - self._last_warn > 1.0:  # a throttled log; the diagnostics carry every event
            self._last_warn = now
            self.node.get_logger().warning(msg)

    def _report(self, level: bytes, msg: str, values: Mapping[str, str]) -> None:
        status = DiagnosticStatus(
            level=level,
            name=f'{self.node.get_fully_qualified_name()}: lockstep',
            message=msg,
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self._diag_pub.publish(array)

    def _finish(self) -> None:
        if self.finished.done():
            return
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
                'ack_mismatches': str(stats.ack_mismatches),
            },
        )
        self.node.get_logger().info(msg)
        self.finished.set_result(stats)


def create_sample_publisher(node: Node, msg_type: type, topic: str) -> Any:
    """A publisher with :func:`lockstep_qos`, for topics that carry one message per sample."""
    return node.create_publisher(msg_type, topic, lockstep_qos())
