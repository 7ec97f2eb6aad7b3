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
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64, UInt64

from gpc_ros.nodes.collectors import IndexedCollector
from gpc_ros.nodes.qos import MODES, diagnostics_qos, lockstep_qos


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
