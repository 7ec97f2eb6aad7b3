# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Relay node: a fault-injecting link between nodes (drops, delays, duplicates; seeded).

Insert it by remapping the publisher's topics to ``<topic><input_suffix>`` (default
``_raw``)::

    controller_node --ros-args -r u:=u_raw -r controller/done:=controller/done_raw
    relay_node --ros-args -p topics:="['u', 'controller/done:std_msgs/msg/UInt64']" \\
        -p drop_probability:=0.05 -p seed:=3

Parameters (read-only unless noted):

``topics`` (string array)
    The topics relayed together, each ``name`` (std_msgs/msg/Float64) or ``name:pkg/msg/Type``.
    They form one **bundle** per message index: the k-th message of every topic is dropped,
    delayed or duplicated together. Relay a per-sample topic with the ack topic that stamps it
    (``u`` with ``controller/done``, ``model`` with ``estimator/done``, ``setpoint`` with
    ``scenario/done``) so that the receiver's pairing of value and sample index survives the
    faults; a lone ack topic (UInt64 sample index) can be relayed by itself.
``input_suffix`` (string, ``_raw``)
    Subscribes ``name + input_suffix``, republishes ``name``.
``drop_probability``, ``duplicate_probability`` (double in [0, 1], dynamic)
    Per bundle.
``delay_s``, ``delay_jitter_s`` (double >= 0, dynamic)
    Each bundle is republished after ``delay_s`` plus a uniform ``[0, delay_jitter_s)``;
    with jitter, bundles can overtake each other.
``faults_from``, ``faults_until`` (integer, dynamic)
    Faults only for bundles ``faults_from <= k < faults_until`` (``faults_until`` 0: no end);
    the others pass straight through.
``seed`` (integer)
    Seed of the random generator: one run is reproducible draw for draw.
``handshake.subscribers``
    ``'topic:count'``: the **last** topic of ``topics`` is taken as the ack of the others; its
    output is created only once its input has a publisher and every output named here has
    ``count`` readers (see :class:`gpc_ros.nodes.gates.ReadyGate`). The plant waits for a
    publisher of every ack, so a run through a relay starts only when the node behind it is
    ready and nothing is lost at the start.

Every injected fault is reported on ``/diagnostics`` (WARN ``<node>: relay``, keys ``bundle``,
``sample`` (the index the bundle's UInt64 ack carries, '' without one), ``fault`` = ``drop``,
``duplicate`` or ``delay``, ``delay_s``, ``topics``); delays without a
drop or duplicate are reported only when ``delay_jitter_s`` > 0 or ``delay_s`` > 0, once per
bundle. Counters (``relayed``, ``dropped``, ``duplicated``) are in :attr:`RelayNode.stats`.
"""

from __future__ import annotations

import math
import random
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import (  # type: ignore[import-untyped]
    DiagnosticArray,
    DiagnosticStatus,
    KeyValue,
)
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import UInt64

from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.gates import HandshakeConfig, ReadyGate
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.nodes.qos import diagnostics_qos, lockstep_qos
from gpc_ros.nodes.recorder_node import message_class

DEFAULT_TYPE = 'std_msgs/msg/Float64'


def _probability(name: str, value: float) -> None:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        msg = f'{name}: must be a probability in [0, 1], got {value!r}'
        raise ValueError(msg)


def _seconds(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0.0):
        msg = f'{name}: must be finite and >= 0, got {value!r}'
        raise ValueError(msg)


def parse_topic(entry: str) -> tuple[str, str]:
    """``'name'`` or ``'name:pkg/msg/Type'`` -> ``(name, type)``."""
    name, _, msgtype = entry.partition(':')
    msgtype = msgtype or DEFAULT_TYPE
    if not name or ' ' in name or msgtype.count('/') != 2:
        msg = f"topics: entries are 'name' or 'name:pkg/msg/Type', got {entry!r}"
        raise ValueError(msg)
    return name, msgtype


@dataclass(frozen=True, slots=True)
class RelayConfig:
    """Settings of the relay node."""

    topics: tuple[str, ...] = field(
        default=('y',),
        metadata={'doc': "relayed together: 'name' or 'name:pkg/msg/Type'", 'read_only': True},
    )
    input_suffix: str = field(
        default='_raw', metadata={'doc': 'subscribe name + suffix', 'read_only': True}
    )
    drop_probability: float = field(
        default=0.0, metadata={'doc': 'probability a bundle is dropped', 'range': (0.0, 1.0)}
    )
    duplicate_probability: float = field(
        default=0.0, metadata={'doc': 'probability a bundle is sent twice', 'range': (0.0, 1.0)}
    )
    delay_s: float = field(default=0.0, metadata={'doc': 'delay of every bundle'})
    delay_jitter_s: float = field(default=0.0, metadata={'doc': 'extra uniform random delay'})
    faults_from: int = field(default=0, metadata={'doc': 'first bundle that may be faulted'})
    faults_until: int = field(
        default=0, metadata={'doc': 'bundles from here pass straight through (0: no end)'}
    )
    seed: int = field(default=0, metadata={'doc': 'random seed', 'read_only': True})

    def __post_init__(self) -> None:
        if not self.topics:
            msg = 'topics: relay at least one topic, got ()'
            raise ValueError(msg)
        names = [parse_topic(entry)[0] for entry in self.topics]
        if len(set(names)) != len(names):
            msg = f'topics: each topic once, got {list(self.topics)!r}'
            raise ValueError(msg)
        if not self.input_suffix or ' ' in self.input_suffix:
            msg = f'input_suffix: must be non-empty without spaces, got {self.input_suffix!r}'
            raise ValueError(msg)
        _probability('drop_probability', self.drop_probability)
        _probability('duplicate_probability', self.duplicate_probability)
        _seconds('delay_s', self.delay_s)
        _seconds('delay_jitter_s', self.delay_jitter_s)
        if self.faults_from < 0 or self.faults_until < 0:
            msg = (
                f'faults_from, faults_until: must be >= 0, got '
                f'{self.faults_from!r}, {self.faults_until!r}'
            )
            raise ValueError(msg)


@dataclass(slots=True)
class RelayStats:
    """What the relay did."""

    bundles: int = 0
    relayed: int = 0
    dropped: int = 0
    duplicated: int = 0
    delayed: int = 0


class RelayNode(Node):
    """Republish bundles of topics with injected drops, delays and duplicates."""

    def __init__(self) -> None:
        super().__init__('relay')
        self.params = ConfigParameters(self, RelayConfig())
        config = self.params.config
        self.rng = random.Random(config.seed)
        self.stats = RelayStats()
        self.topics = [parse_topic(entry) for entry in config.topics]
        qos = lockstep_qos()
        # Every output but the last (the ack) at once; the ack's output only once its input
        # has a publisher and the others have their readers: the plant, which waits for a
        # publisher of every ack, then starts only when the node behind the relay is ready.
        *values, (self._ack, ack_type) = self.topics
        self.pubs = {
            name: self.create_publisher(message_class(msgtype), name, qos)
            for name, msgtype in values
        }
        self._ack_type = message_class(ack_type)
        self._queues: dict[str, list[bytes]] = {name: [] for name, _ in self.topics}
        self._diag = self.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())
        self._timers: list[Any] = []
        suffix = config.input_suffix
        self.subs = [
            self.create_subscription(
                message_class(msgtype), name + suffix, self._receiver(name), qos, raw=True
            )
            for name, msgtype in self.topics
        ]
        handshake = ConfigParameters(self, HandshakeConfig(), prefix='handshake.').config
        self.gate = ReadyGate(self, handshake.counts(), self.pubs, self._wait_for_ack_input)

    def _wait_for_ack_input(self) -> None:
        self._ack_timer = self.create_timer(0.02, self._create_ack_output)

    def _create_ack_output(self) -> None:
        if not self.count_publishers(self._ack + self.params.config.input_suffix):
            return
        self._ack_timer.cancel()
        self.pubs[self._ack] = self.create_publisher(self._ack_type, self._ack, lockstep_qos())
        self.get_logger().info(f'relaying {", ".join(n for n, _ in self.topics)}')

    def _receiver(self, topic: str) -> Any:
        def receive(data: bytes) -> None:
            if not self.context.ok():  # SIGINT is shutting rclpy down: publishing would raise
                return
            self._queues[topic].append(data)
            while all(self._queues.values()):
                bundle = {name: queue.pop(0) for name, queue in self._queues.items()}
                self._bundle(bundle)

        return receive

    def _faulted(self, k: int) -> bool:
        cfg = self.params.config
        return k >= cfg.faults_from and (cfg.faults_until == 0 or k < cfg.faults_until)

    def _bundle(self, bundle: dict[str, bytes]) -> None:
        cfg = self.params.config
        k = self.stats.bundles
        self.stats.bundles += 1
        # Draw the same numbers for every bundle, so a run's faults depend on the seed only.
        drop_draw, dup_draw, jitter_draw = self.rng.random(), self.rng.random(), self.rng.random()
        if not self._faulted(k):
            self._send(bundle)
            return
        if drop_draw < cfg.drop_probability:
            self.stats.dropped += 1
            self._report(k, 'drop', 0.0, bundle)
            return
        delay = cfg.delay_s + cfg.delay_jitter_s * jitter_draw
        copies = 2 if dup_draw < cfg.duplicate_probability else 1
        if copies == 2:
            self.stats.duplicated += 1
            self._report(k, 'duplicate', delay, bundle)
        elif delay > 0.0:
            self._report(k, 'delay', delay, bundle)
        if delay <= 0.0:
            for _ in range(copies):
                self._send(bundle)
            return
        self.stats.delayed += 1
        holder: list[Any] = []

        def fire() -> None:
            holder[0].cancel()
            self.destroy_timer(holder[0])
            self._timers.remove(holder[0])
            for _ in range(copies):
                self._send(bundle)

        timer = self.create_timer(delay, fire)
        holder.append(timer)
        self._timers.append(timer)

    def _send(self, bundle: dict[str, bytes]) -> None:
        for name, data in bundle.items():  # the order of `topics`: value before its ack
            pub = self.pubs.get(name)
            if pub is not None:
                pub.publish(data)
        self.stats.relayed += 1

    def _sample_of(self, bundle: dict[str, bytes]) -> str:
        """The sample index the bundle's ack carries ('' if the last topic is not UInt64)."""
        if self._ack_type is not UInt64:
            return ''
        return str(deserialize_message(bundle[self._ack], UInt64).data)

    def _report(self, k: int, fault: str, delay: float, bundle: dict[str, bytes]) -> None:
        names = ','.join(name for name, _ in self.topics)
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN,
            name=f'{self.get_fully_qualified_name()}: relay',
            message=f'bundle {k} of {names}: {fault}' + (f' ({delay:.3f} s)' if delay else ''),
            values=[
                KeyValue(key='bundle', value=str(k)),
                KeyValue(key='sample', value=self._sample_of(bundle)),
                KeyValue(key='fault', value=fault),
                KeyValue(key='delay_s', value=repr(delay)),
                KeyValue(key='topics', value=names),
            ],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag.publish(array)


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``relay_node``."""
    return run_node(RelayNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
