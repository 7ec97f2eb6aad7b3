# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Recorder node: a rosbag2 (Jazzy, metadata version 9, MCAP storage) bag of the run.

Parameters (all read-only, ``recorder`` node):

``bag_path`` (string, required)
    The bag directory to create; an existing path is an error (exit code 1), never overwritten.
``topics`` (string array, default ``[]``: every topic)
    Topics to record, each ``name`` (type discovered from the graph) or
    ``name:pkg/msg/Type``; empty: every topic of the graph, each from when it has a
    publisher (``ros2 bag record -a``; hidden ``/_...`` topics and ``/rosout`` left out), so a
    recorder started by hand records the whole stack. ``/parameter_events`` is always
    recorded.
``snapshot_nodes`` (string array, default ``[]``)
    Nodes whose parameters are stored at the start; empty: every node visible
    ``snapshot_delay_s`` after the start. ``/clock`` is subscribed only once the snapshot is
    written, so a plant that waits for its ``/clock`` subscribers starts after it. A named node
    is waited for (reported every 10 s until it answers); of every visible node, one that has not
    answered after 10 s is left out.
``snapshot_delay_s`` (double, 0.5), ``qos_depth`` (integer, 1000), ``flush_period_s`` (double,
    1.0: close the pending MCAP chunk and flush the file this often; 0: only at the end).
``scenario_file`` (string, ``''``)
    The scenario's params file, stored by name and text in ``/gpc/run_info``; empty: the first
    ``--params-file`` of the recorder's own command line, if any.
``credit_topic`` (string, ``''``), ``credit_every`` (integer, 10)
    Publish the last sample written (``/clock`` messages - 1) as UInt64 on ``credit_topic``
    every ``credit_every`` samples and every 0.1 s when it moved: the plant's flow control
    (``lockstep.credit_topic``), which also holds the end of the run until the last sample is
    written.

Bag layout: ``<bag_path>/metadata.yaml`` (rosbag2 version 9, storage identifier ``mcap``) and
``<bag_path>/<name>.mcap``; messages are the raw CDR bytes received (``raw=True``), stamped with
the wall-clock receive time in ns. ``/gpc/param_snapshot`` (std_msgs/String) holds one message
per snapshot node: the YAML of ``{'/node': {'ros__parameters': {...}}}``, loadable as a params
file; later changes are on ``/parameter_events``. ``/gpc/param_snapshot_end`` holds the same
documents at the end (written when the bag is closed: each start snapshot with every later
``/parameter_events`` change of that node applied, so it needs no service call to a node that
may be stopping too). ``/gpc/run_info`` (std_msgs/String, YAML) holds the package version, the
scenario file's name and text and the recorder's parameters; the short entries are also in
metadata.yaml's ``custom_data`` (``gpc_ros.package_version``, ...). SIGINT and SIGTERM close the
bag cleanly.
"""

from __future__ import annotations

import importlib
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from rosbags.interfaces import Nodetype
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore
from std_msgs.msg import String, UInt64

from gpc_ros.bag.io import (
    RUN_INFO_TOPIC,
    SNAPSHOT_END_TOPIC,
    SNAPSHOT_TOPIC,
    custom_data,
    run_info_document,
)
from gpc_ros.nodes.common import NodeFailure, run_node
from gpc_ros.nodes.param_tools import params_yaml, to_python
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.nodes.qos import lockstep_qos

PARAMETER_EVENTS = '/parameter_events'
PARAMETER_EVENT_TYPE = 'rcl_interfaces/msg/ParameterEvent'
STRING = 'std_msgs/msg/String'
DISCOVERY_POLL_S = 0.02
"""How often the graph is looked at for the topics still to subscribe and the snapshot
nodes' parameter services (until all are found)."""
LATE_DISCOVERY_POLL_S = 0.1
"""The same once ``/clock`` is subscribed (the run has started)."""
SNAPSHOT_RETRY_S = 0.3
"""A snapshot request without an answer is sent again after this long (see
:meth:`RecorderNode._request_snapshots`)."""
SNAPSHOT_WARN_S = 10.0
"""A snapshot node that has not answered is reported after this long, and again every as long."""
LAST_LINE_LINGER_S = 0.3
"""Seconds the recorder waits after its last log line before its node (and the node's rosout
writer) is destroyed, as :func:`gpc_ros.nodes.common.run_node` lingers after ``StopNode``."""


@dataclass(frozen=True, slots=True)
class RecorderConfig:
    """What to record and where."""

    bag_path: str = field(default='', metadata={'doc': 'bag directory', 'read_only': True})
    topics: tuple[str, ...] = field(
        default=(),
        metadata={
            'doc': 'topics, name or name:pkg/msg/Type (empty: every topic of the graph)',
            'read_only': True,
        },
    )
    snapshot_nodes: tuple[str, ...] = field(
        default=(), metadata={'doc': 'nodes to snapshot (empty: all)', 'read_only': True}
    )
    snapshot_delay_s: float = field(default=0.5, metadata={'read_only': True})
    qos_depth: int = field(default=1000, metadata={'read_only': True, 'range': (1, 100000)})
    flush_period_s: float = field(default=1.0, metadata={'read_only': True})
    scenario_file: str = field(
        default='',
        metadata={
            'doc': "scenario params file stored in /gpc/run_info ('': the first --params-file)",
            'read_only': True,
        },
    )
    credit_topic: str = field(
        default='',
        metadata={
            'doc': 'publish the last sample written (count of /clock messages - 1) on this '
            "UInt64 topic, for the plant's flow control; '' off",
            'read_only': True,
        },
    )
    credit_every: int = field(
        default=10,
        metadata={
            'doc': 'publish the credit every this many samples (and every 0.1 s when it moved)',
            'read_only': True,
        },
    )

    def __post_init__(self) -> None:
        for name in ('snapshot_delay_s', 'flush_period_s'):
            if not getattr(self, name) >= 0.0:
                msg = f'{name}: must be >= 0, got {getattr(self, name)!r}'
                raise ValueError(msg)


def params_files(argv: Sequence[str]) -> list[str]:
    """The ``--params-file`` arguments after ``--ros-args`` in a command line."""
    if '--ros-args' not in argv:
        return []
    rest = list(argv[list(argv).index('--ros-args') + 1 :])
    return [rest[i + 1] for i, arg in enumerate(rest[:-1]) if arg == '--params-file']


def apply_parameter_event(values: dict[str, Any], event: Any) -> None:
    """Apply one ``rcl_interfaces/ParameterEvent`` (new, changed, deleted) to ``values``."""
    for parameter in (*event.new_parameters, *event.changed_parameters):
        values[parameter.name] = to_python(parameter.value)
    for parameter in event.deleted_parameters:
        values.pop(parameter.name, None)


def message_class(msgtype: str) -> Any:
    """``'std_msgs/msg/Float64'`` -> the rclpy message class."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


def _referenced_types(field_type: Any) -> list[str]:
    """The message types a rosbags field type refers to (itself, or its elements)."""
    kind, rest = field_type
    if kind == Nodetype.NAME:
        return [rest]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _referenced_types(rest[0])
    return []


class MessageDefinitions:
    """The rosbags typestore of the recorded types, read from their installed ``.msg`` files.

    rosbags' whole Jazzy store takes 0.2 s of CPU to build (hundreds of dataclasses), while the
    recorder starts with six node processes on two cores; a bag needs the definition and the
    type hash of the few types it records. Each type, with the types it uses, is read from
    ``share/<package>/msg/<Type>.msg`` under ``sys.prefix`` and every ``AMENT_PREFIX_PATH``
    entry (the same text the Jazzy store was generated from: the test compares definitions
    and hashes); a type without a ``.msg`` there (or one that does not parse) comes from the
    Jazzy store, built on first need.
    """

    def __init__(self) -> None:
        self.local: Typestore = get_typestore(Stores.EMPTY)
        self._jazzy: Typestore | None = None
        prefixes = [sys.prefix, *os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)]
        self.share_dirs = [Path(p) / 'share' for p in dict.fromkeys(prefixes) if p]

    def jazzy(self) -> Typestore:
        """rosbags' ROS 2 Jazzy store (built once)."""
        if self._jazzy is None:
            self._jazzy = get_typestore(Stores.ROS2_JAZZY)
        return self._jazzy

    def store_for(self, msgtype: str) -> Typestore:
        """A typestore that knows ``msgtype`` (``pkg/msg/Type``) and every type it uses."""
        try:
            self._register(msgtype)
        except (OSError, ValueError, LookupError, TypeError):
            return self.jazzy()
        return self.local

    def _register(self, msgtype: str) -> None:
        if msgtype in self.local.fielddefs:
            return
        package, kind, name = msgtype.split('/')
        for share in self.share_dirs:
            path = share / package / kind / f'{name}.msg'
            if path.is_file():
                break
        else:
            msg = f'no {package}/{kind}/{name}.msg under {self.share_dirs}'
            raise LookupError(msg)
        types = get_types_from_msg(path.read_text(), msgtype)
        for _, fields in types.values():
            for _, field_type in fields:
                for used in _referenced_types(field_type):
                    self._register(used)
        self.local.register(types)


class RecorderNode(Node):
    """Record topics (raw CDR) and parameter snapshots into a new bag."""

    def __init__(self) -> None:
        super().__init__('recorder')
        self.params = ConfigParameters(self, RecorderConfig())
        config = self.params.config
        self.config = config
        if not config.bag_path:
            msg = "bag_path: required (-p bag_path:=bags/run1), got ''"
            raise ValueError(msg)
        path = Path(config.bag_path)
        if path.exists():
            msg = f'bag path {path} exists already; not overwriting (choose a new bag_path)'
            raise FileExistsError(msg)
        self.definitions = MessageDefinitions()
        files = params_files(sys.argv)
        scenario = config.scenario_file or (files[0] if files else None)
        self.run_info = run_info_document(source='recorder', scenario_file=scenario)
        self.run_info['params_files'] = files
        self.run_info['recorder'] = {
            'topics': list(config.topics),
            'flush_period_s': config.flush_period_s,
            'qos_depth': config.qos_depth,
        }
        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in custom_data(self.run_info).items():
            writer.set_custom_data(key, value)
        writer.open()
        self.writer: Writer | None = writer
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        # Each snapshot node's parameters as they stand now: the start snapshot, then every
        # /parameter_events change of that node (the end snapshot).
        self.live_params: dict[str, dict[str, Any]] = {}
        try:
            info = writer.add_connection(
                RUN_INFO_TOPIC, STRING, typestore=self.definitions.store_for(STRING)
            )
            text = yaml.safe_dump(self.run_info, sort_keys=False)
            writer.write(info, time.time_ns(), serialize_message(String(data=text)))
            self._start(config, path, writer)
        except BaseException:
            # A SIGINT while the node is still being built: leave a complete, readable bag.
            self.close()
            raise

    def _start(self, config: RecorderConfig, path: Path, writer: Writer) -> None:
        self.subscriptions_: list[Any] = []
        self.pending: dict[str, str | None] = {}
        self.credit_pub: Any = (
            self.create_publisher(UInt64, config.credit_topic, lockstep_qos())
            if config.credit_topic
            else None
        )
        for entry in config.topics:
            name, _, msgtype = entry.partition(':')
            self.pending[self.resolve_topic_name(name)] = msgtype or None
        self.pending.pop(PARAMETER_EVENTS, None)
        self._seen: set[str] = {*self.pending, PARAMETER_EVENTS}
        """Topics ever pending (with ``topics`` empty, each new graph topic is added once)."""
        self._subscribe(PARAMETER_EVENTS, PARAMETER_EVENT_TYPE, QoSProfile(depth=1000))
        self.snapshot_conn = writer.add_connection(
            SNAPSHOT_TOPIC, STRING, typestore=self.definitions.store_for(STRING)
        )
        self.snapshot_end_conn = writer.add_connection(
            SNAPSHOT_END_TOPIC, STRING, typestore=self.definitions.store_for(STRING)
        )
        self.snapshots: dict[str, str] = {}
        self._param_clients: dict[str, AsyncParameterClient] = {}
        # /clock is subscribed only after the start snapshot: the plant waits for its /clock
        # subscribers before sample 0, so the snapshot always precedes the run.
        self._awaiting: set[str] = set()
        self._sent_at: dict[str, float] = {}
        self._snapshot_done = False
        self._snapshot_started = self._snapshot_warned_at = 0.0
        self._started = time.monotonic()
        # Polled fast: every responder waits for these readers before its first answer.
        self._discovery = self.create_timer(DISCOVERY_POLL_S, self._discover)
        self._snapshot_timer = self.create_timer(0.1, self._snapshot)
        if config.snapshot_nodes:
            self._snapshot()  # named nodes: ask as soon as each one's services are up
        if config.flush_period_s > 0:
            self.create_timer(config.flush_period_s, self.flush)
        if self.credit_pub is not None:
            # Between the every-credit_every messages too: the plant ends the run only once
            # its last sample is written, whatever its index.
            self._credited = 0
            self.create_timer(0.1, self._publish_credit)
        self.get_logger().info(f'recording into {path}')

    def _publish_credit(self) -> None:
        """Publish the last sample written (``/clock`` messages - 1), once per new count."""
        written = self.counts.get('/clock', 0)
        if written > self._credited:
            self._credited = written
            self.credit_pub.publish(UInt64(data=written - 1))

    # -- topics -----------------------------------------------------------------------------
    def _qos_for(self, topic: str) -> QoSProfile:
        """Match the publishers: transient local/reliable only if every publisher offers it."""
        infos = self.get_publishers_info_by_topic(topic)
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        # Transient local only when publishers are known to offer it: a typed topic is
        # subscribed before any publisher exists, and a volatile publisher would not match.
        durable = bool(infos) and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        )
        return QoSProfile(
            depth=self.config.qos_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE,
        )

    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile) -> None:
        if self.writer is None:
            return
        try:
            store = self.definitions.store_for(msgtype)
            connection = self.writer.add_connection(topic, msgtype, typestore=store)
            cls = message_class(msgtype)
        except Exception as exc:
            self.get_logger().error(f'cannot record {topic} ({msgtype}): {exc}')
            return
        self.connections[topic] = connection
        self.counts[topic] = 0

        clock = topic == '/clock' and self.credit_pub is not None
        events = topic == PARAMETER_EVENTS

        def write(data: bytes) -> None:
            if self.writer is not None:
                try:
                    self.writer.write(connection, time.time_ns(), data)
                except OSError as exc:
                    self._storage_failed(exc)
                self.counts[topic] += 1
                if clock and self.counts[topic] % self.config.credit_every == 0:
                    self._publish_credit()
                if events:
                    self._track(data, cls)

        self.subscriptions_.append(self.create_subscription(cls, topic, write, qos, raw=True))

    def _track(self, data: bytes, cls: Any) -> None:
        """Apply a parameter event to the live parameters of a snapshot node."""
        event = deserialize_message(data, cls)
        values = self.live_params.get(event.node)
        if values is not None:
            apply_parameter_event(values, event)

    def _discover(self) -> None:
        every = not self.config.topics
        graph = dict(self.get_topic_names_and_types())
        if every:  # new topics of the graph join the pending ones (each once)
            new = [t for t in graph if t not in self._seen and not t.startswith('/_')]
            for topic in new:
                self._seen.add(topic)
                if topic != '/rosout':
                    self.pending.setdefault(topic, None)
        if not self.pending:
            if not every:
                self._discovery.cancel()
            return
        for topic, msgtype in list(self.pending.items()):
            if topic == '/clock' and not self._snapshot_done:
                continue
            known = msgtype or next(iter(graph.get(topic, [])), None)
            if known is None or (msgtype is None and not self.count_publishers(topic)):
                continue
            del self.pending[topic]
            self._subscribe(topic, known, self._qos_for(topic))
            if topic == '/clock' and (self.pending or every):
                # The run starts: topics still missing are looked for less often.
                self._discovery.cancel()
                self._discovery = self.create_timer(LATE_DISCOVERY_POLL_S, self._discover)

    # -- parameter snapshot -----------------------------------------------------------------
    def _snapshot(self) -> None:
        # The delay lets "every visible node" appear; named nodes are simply waited for.
        named = bool(self.config.snapshot_nodes)
        if not named and time.monotonic() - self._started < self.config.snapshot_delay_s:
            return
        self._snapshot_timer.cancel()
        me = self.get_fully_qualified_name()
        names = list(self.config.snapshot_nodes) or [
            (ns.rstrip('/') + '/' + n) for n, ns in self.get_node_names_and_namespaces()
        ]
        for name in names:
            full = '/' + name.lstrip('/')
            if full != me and full not in self._param_clients:
                self._param_clients[full] = AsyncParameterClient(self, full)
                self._awaiting.add(full)
        self._snapshot_started = time.monotonic()
        self._snapshot_warned_at = 0.0
        self._snapshot_done = not self._awaiting
        self._snapshot_timer = self.create_timer(DISCOVERY_POLL_S, self._request_snapshots)

    def _request_snapshots(self) -> None:
        now = time.monotonic()
        waited = now - self._snapshot_started
        if not self._snapshot_done and waited > self._snapshot_warned_at + SNAPSHOT_WARN_S:
            self._snapshot_warned_at = waited
            missing = ', '.join(sorted(self._awaiting))
            if self.config.snapshot_nodes:
                # Named nodes are part of the run: the run starts only after their snapshot (the
                # plant waits for our /clock reader), so a slow node (a late joiner on another
                # host, a loaded machine) is waited for, never left out of the bag.
                self.get_logger().warning(
                    f'no parameter snapshot from {missing} after {waited:.0f} s: '
                    'the run waits for it (snapshot_nodes)'
                )
            else:
                self.get_logger().warning(f'no parameter snapshot from {missing} after 10 s')
                self._snapshot_done = True
        if self._snapshot_done:
            self._snapshot_timer.cancel()
            return
        # A request sent while discovery is still matching the service's response writer to
        # our reader is answered into the void (rmw_fastrtps waits only 100 ms for the match:
        # "failed to send response (timeout)"), so a request without an answer is sent again.
        for name, client in list(self._param_clients.items()):
            if name not in self._awaiting:
                del self._param_clients[name]
                continue
            sent = self._sent_at.get(name)
            if (sent is None or now - sent > SNAPSHOT_RETRY_S) and client.services_are_ready():
                self._sent_at[name] = now
                client.list_parameters(callback=self._listed(name, client))

    def _listed(self, name: str, client: AsyncParameterClient) -> Any:
        def listed(future: Future) -> None:
            names = list(future.result().result.names)
            client.get_parameters(names, callback=self._got(name, names))

        return listed

    def _got(self, name: str, names: Sequence[str]) -> Any:
        def got(future: Future) -> None:
            if name not in self._awaiting:  # the answer to a repeated request
                return
            values = {n: to_python(v) for n, v in zip(names, future.result().values, strict=True)}
            text = params_yaml(name, values)
            self.snapshots[name] = text
            self.live_params[name] = dict(values)
            if self.writer is not None:
                data = serialize_message(String(data=text))
                self.writer.write(self.snapshot_conn, time.time_ns(), data)
            self._awaiting.discard(name)
            if not self._awaiting:
                self._snapshot_done = True
                self._discover()  # /clock now, not at the next poll: the plant waits for it

        return got

    # -- file -------------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the pending MCAP chunk and flush the file (bounds what SIGKILL can lose).

        Relies on rosbags 0.11's ``McapWriter`` (``close_chunk``, ``bio``); a no-op otherwise.
        """
        storage = getattr(self.writer, 'storage', None)
        chunk = getattr(storage, 'chunk', None)
        if storage is None or chunk is None or not getattr(chunk, 'msgs', None):
            return
        try:
            storage.close_chunk()
            storage.bio.flush()
        except OSError as exc:
            self._storage_failed(exc)

    def _storage_failed(self, exc: OSError) -> None:
        """The bag cannot be written (disk full, device gone): stop the recorder, exit 1.

        The other nodes go on (the plant stops waiting for the credit); what reached the disk
        is read back with ``gpc-ros bag recover``.
        """
        path = self.config.bag_path
        why = exc.strerror or str(exc)
        self.writer = None  # nothing more is written; close() must not write either
        msg = (
            f'cannot write the bag {path}: {why} (gpc-ros bag recover {path} reads what is there)'
        )
        self.get_logger().error(msg)
        raise NodeFailure(msg) from None

    def write_end_snapshots(self) -> None:
        """One ``/gpc/param_snapshot_end`` message per node snapshotted at the start."""
        if self.writer is None or not hasattr(self, 'snapshot_end_conn'):
            return
        for name in sorted(self.live_params):
            data = serialize_message(String(data=params_yaml(name, self.live_params[name])))
            self.writer.write(self.snapshot_end_conn, time.time_ns(), data)

    def close(self) -> None:
        """Write the end snapshots, the summary and metadata.yaml; safe to call twice."""
        if self.writer is not None:
            self.write_end_snapshots()
            writer, self.writer = self.writer, None
            writer.close()
            total = sum(self.counts.values())
            self.get_logger().info(f'closed {writer.path} with {total} messages')

    def destroy_node(self) -> None:
        self.close()
        # The node's rosout writer goes with it: a sample not yet taken by a reader is lost
        # with its writer (the "closed" line of a stop 40 ms after the start never reached an
        # observer, 1 in about 16 runs). Fast DDS's own threads deliver it meanwhile.
        time.sleep(LAST_LINE_LINGER_S)
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``recorder``: ``recorder --ros-args -p bag_path:=bags/run1``.

    Runs on rclpy's EventsExecutor like every node (:func:`gpc_ros.nodes.common.make_executor`);
    with the default executor the recorder loses messages above about 2,500 per second.
    """
    # closing a large bag may take a while: a long grace before the stop watchdog
    return run_node(RecorderNode, sys.argv if args is None else args, stop_grace_s=60.0)


if __name__ == '__main__':
    sys.exit(main())
