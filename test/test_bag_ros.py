"""A recorded multi-process run: what the nodes published is what the bag and ``bag export``
give back, for every message type of the stack; ``bag report`` equals the in-process run.

One run of the demo (stirred tank, supervisor on, inlet-flow steps) shortened to 120 samples:
Float64, Float64MultiArray, String (supervisor decisions), UInt64 (acks), rosgraph_msgs/Clock,
diagnostic_msgs/DiagnosticArray and rcl_interfaces/ParameterEvent (the supervisor's retunes
of the controller). An observer (a node of its own beside the launcher) subscribes to every
topic with ``raw=True`` and keeps the serialised bytes the publishers sent.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import pickle
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip('rclpy')

from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from gpc_ros.bag.command import load
from gpc_ros.bag.export import message_dict, write_csv
from gpc_ros.bag.io import read_bag
from gpc_ros.bag.report import report_bag
from gpc_ros.nodes import launch_env, launcher, run_plan
from gpc_ros.nodes.qos import diagnostics_qos, lockstep_qos
from gpc_ros.nodes.recorder_node import message_class
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process
from gpc_ros.sim.metrics import segment_metrics

ROOT = Path(__file__).resolve().parents[1]
# the demo before issue 15: these tests' assertions are about that run (decisions at 70, 79)
SCENARIO = ROOT / 'test' / 'data' / 'stirred_tank_2400s.yaml'
DURATION_S = 960.0  # 120 samples; the supervisor's first retunes come at samples 70 and 79


def _stack() -> Any:
    params = load_params_file(SCENARIO)
    params['scenario']['duration_s'] = DURATION_S
    return build_stack(params)


class Tap:
    """Raw bytes of every message on the recorded topics, in arrival order."""

    def __init__(self, node: Any, topics: dict[str, str]) -> None:
        self.lock = threading.Lock()
        self.raw: dict[str, list[bytes]] = {t: [] for t in topics}
        for topic, msgtype in topics.items():
            if topic == '/diagnostics':
                qos = diagnostics_qos()
            elif topic == '/parameter_events':
                qos = QoSProfile(depth=1000)
            else:
                qos = lockstep_qos()
            node.create_subscription(
                message_class(msgtype), topic, self._keep(topic), qos, raw=True
            )

    def count(self) -> int:
        with self.lock:
            return sum(len(v) for v in self.raw.values())

    def _keep(self, topic: str) -> Any:
        def keep(data: bytes) -> None:
            with self.lock:
                self.raw[topic].append(bytes(data))

        return keep


class TapNode:
    """A :class:`Tap` on a node of its own (own context and executor, spun in a thread).

    The tap has no flow control (the recorder has: the plant ends the run only once the
    recorder has written every sample) and lags behind under load; a datagram it then loses
    is sent again only at the writer's next heartbeat (Fast DDS: every 3 s), and the
    reliable reader holds every later message until then. The launcher
    stopped the nodes 0.5 s after the plant's final report, so the tap lost the rest of the
    run from the gap on (reproduced under load: "/clock: 121 recorded, 50 seen by the
    observer; first difference at 50: ... seen []"; a gap at sample 0 is the earlier "the
    observer saw nothing on /clock"). So the run lingers one heartbeat period
    (:data:`gpc_ros.nodes.launcher.REMOTE_LINGER_S`, the same repair wait as across machines) and
    the tap, on a node of its own, is drained after the run (:meth:`drain`).
    """

    def __init__(self, domain_id: int, topics: dict[str, str]) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('test_bag_tap', context=self.context)
        self.tap = Tap(self.node, topics)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def drain(self) -> None:
        """Take every message the readers hold: spin until a wait finds nothing ready.

        Called once the run's processes are stopped, so nothing new comes; a message already
        received makes the wait return at once, so a wait that times out means none is left.
        """
        self._stop.set()
        self._thread.join()
        while True:
            before = self.tap.count()
            self.executor.spin_once(timeout_sec=0.5)
            if self.tap.count() == before:
                return

    def close(self) -> None:
        from rclpy.utilities import try_shutdown

        self._stop.set()
        self._thread.join()
        self.executor.shutdown()
        self.node.destroy_node()
        try_shutdown(context=self.context)


def run_tapped(work: Path) -> tuple[Path, dict[str, list[bytes]], str]:
    """The demo through :func:`gpc_ros.nodes.launcher.run_stack` with a :class:`TapNode`
    beside it: ``(bag, the tap's raw bytes per topic, the failures and node logs)``."""
    bag = work / 'bag'
    stack = _stack()
    plan = run_plan.make_plan(
        stack, scenario_file=SCENARIO, bag_path=bag,
        overrides={'scenario': {'duration_s': DURATION_S}},
    )  # fmt: skip
    # The tap is one more subscriber of every topic: the start handshake counts matched
    # subscribers, so each count goes up by one (else the tap could stand in for the
    # recorder and the run start before the recorder listens).
    overrides = {node: dict(values) for node, values in plan.overrides.items()}
    for values in overrides.values():
        for key in ('lockstep.wait_for_subscribers', 'handshake.subscribers'):
            if key in values:
                values[key] = [_one_more(entry) for entry in values[key]]
    plan = dataclasses.replace(plan, overrides=overrides)
    types = {
        '/clock': 'rosgraph_msgs/msg/Clock',
        '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
        '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
    }
    graph = {t: types.get(t) or _type_of(t) for t in ('/' + t.lstrip('/') for t in stack.topics)}
    graph.update(types)
    lease = launch_env.lease_domain('free')
    try:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        tap = TapNode(lease.domain_id, graph)
        try:
            run_dir = Path(tempfile.mkdtemp(dir=work))
            result = launcher.run_stack(
                plan,
                domain_id=lease.domain_id,
                work_dir=run_dir,
                linger_s=launcher.REMOTE_LINGER_S,  # the writers' repair of the tap's losses
            )
            tap.drain()
            raw = dict(tap.tap.raw)
        finally:
            tap.close()
    finally:
        lease.release()
    logs = '\n'.join(f'--- {p.name}\n{p.read_text()}' for p in sorted(run_dir.glob('*.log')))
    failures = '' if result.ok else f'{result.failures}\n{logs}'
    return bag, raw, failures


TAPPED_RUN = """
import pickle, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from test_bag_ros import run_tapped
bag, raw, failures = run_tapped(Path(sys.argv[2]))
Path(sys.argv[3]).write_bytes(pickle.dumps((str(bag), raw, failures)))
"""
"""The tapped run in a process of its own: the observer shares no ROS state (contexts,
participants, executors) with the tests that ran before in the pytest process."""


@dataclasses.dataclass(frozen=True)
class Tapped:
    raw: dict[str, list[bytes]]
    """What the observer received, per topic, in arrival order."""


@pytest.fixture(scope='module')
def recorded(
    tmp_path_factory: pytest.TempPathFactory, module_ros_domain_id: int
) -> tuple[Path, Tapped, Any]:
    work = tmp_path_factory.mktemp('stack')
    out = work / 'tapped.pickle'
    env = {**os.environ, 'ROS_LOG_DIR': str(work / 'roslog')}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    command = [sys.executable, '-c', TAPPED_RUN, str(Path(__file__).parent), str(work), str(out)]
    done = subprocess.run(
        command, env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0 and out.exists(), done.stdout + done.stderr
    bag, raw, failures = pickle.loads(out.read_bytes())  # our own file
    assert not failures, failures
    return Path(bag), Tapped(raw), _stack()


def _stamp(data: bytes, msgtype: str) -> int:
    msg: Any = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, msgtype)
    stamp = msg.stamp if hasattr(msg, 'stamp') else msg.header.stamp
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def _writer(data: bytes, msgtype: str) -> str:
    """The node that sent an event: ``node`` of a ParameterEvent, the node named before the
    ':' of a DiagnosticArray's first status."""
    msg: Any = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(data, msgtype)
    if hasattr(msg, 'node'):
        return str(msg.node)
    return str(msg.status[0].name).split(':', 1)[0] if msg.status else ''


def _difference(topic: str, recorded: list[bytes], published: list[bytes]) -> str:
    """Where the bag and the observer part: counts and the first index that differs."""
    first = next(
        (i for i, (a, b) in enumerate(zip(recorded, published, strict=False)) if a != b),
        min(len(recorded), len(published)),
    )
    return (
        f'{topic}: {len(recorded)} recorded, {len(published)} seen by the observer; first '
        f'difference at {first}: recorded {recorded[first : first + 1]!r}, seen '
        f'{published[first : first + 1]!r}'
    )


def _one_more(entry: str) -> str:
    topic, _, count = str(entry).rpartition(':')
    return f'{topic}:{int(count) + 1}'


def _type_of(topic: str) -> str:
    from gpc_ros.bag.io import RECORD_TOPICS

    extra = {
        '/estimator/health': 'std_msgs/msg/Float64MultiArray',
        '/controller/diagnostics': 'std_msgs/msg/Float64MultiArray',
        '/supervisor/performance': 'std_msgs/msg/Float64MultiArray',
        '/plant/true_model': 'std_msgs/msg/Float64MultiArray',
    }
    return RECORD_TOPICS.get(topic) or extra[topic]


def _bag_raw(bag: Path) -> tuple[dict[str, list[bytes]], dict[str, str]]:
    raw: dict[str, list[bytes]] = {}
    types: dict[str, str] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for c in reader.connections:
            types[c.topic] = c.msgtype
        for connection, _, data in reader.messages():
            raw.setdefault(connection.topic, []).append(bytes(data))
    return raw, types


def test_bag_holds_the_published_bytes_and_opens_with_mcap(
    recorded: tuple[Path, Tapped, Any],
) -> None:
    from mcap.reader import make_reader

    bag, tap, _ = recorded
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    raw, types = _bag_raw(bag)
    n_samples = len(raw['/clock'])
    run_start_ns = int(read_bag(bag, topics=()).topics['/clock'].stamps_ns[0])
    waited = {'/clock', '/y', '/u_applied', '/u', '/setpoint', '/model', '/controller/done'}
    waited |= {'/scenario/done', '/estimator/done', '/supervisor/done', '/supervisor/performance'}
    seen_types = set()
    for topic, published in tap.raw.items():
        recorded_raw = raw.get(topic, [])
        assert published, f'the observer saw nothing on {topic}'
        if topic in ('/diagnostics', '/parameter_events'):
            # events: what the observer saw from sample 0 on (every node and the recorder
            # matched by then) is in the bag, in the same order; a node's declarations at
            # its start can go out before any subscriber matched it
            # (DDS orders each writer's messages, not those of different writers)
            later = [m for m in published if _stamp(m, types[topic]) >= run_start_ns]
            assert later, topic
            for writer in {_writer(m, types[topic]) for m in later}:
                positions = [
                    recorded_raw.index(m) for m in later if _writer(m, types[topic]) == writer
                ]
                assert positions == sorted(positions), (topic, writer)
        elif topic in waited:
            assert recorded_raw == published, _difference(topic, recorded_raw, published)
        else:
            # not in the start handshake: the observer may have joined after sample 0
            if types[topic] != 'std_msgs/msg/String':
                assert len(recorded_raw) >= n_samples - 3, topic
            assert recorded_raw[len(recorded_raw) - len(published) :] == published, topic
        seen_types.add(types[topic])
    assert {
        'std_msgs/msg/Float64', 'std_msgs/msg/Float64MultiArray', 'std_msgs/msg/String',
        'std_msgs/msg/UInt64', 'rosgraph_msgs/msg/Clock', 'diagnostic_msgs/msg/DiagnosticArray',
        'rcl_interfaces/msg/ParameterEvent',
    } <= seen_types  # fmt: skip
    (mcap_file,) = bag.glob('*.mcap')
    with mcap_file.open('rb') as stream:
        counts: dict[str, int] = {}
        for _, channel, _ in make_reader(stream).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {t: len(v) for t, v in raw.items()}


def test_export_reads_back_what_the_nodes_published(
    recorded: tuple[Path, Tapped, Any], tmp_path: Path
) -> None:
    """Export against the bag's bytes decoded by rclpy (not rosbags, which export uses); the
    test above shows those bytes are the ones the publishers sent."""
    bag, tap, _ = recorded
    data = load(bag)
    out = tmp_path / 'run.csv'
    with out.open('w', newline='') as stream:
        write_csv(data, stream, topics=[*tap.raw])
    rows = list(csv.DictReader(out.open()))
    raw, types = _bag_raw(bag)
    assert len(rows) == data.n_samples == len(raw['/clock'])

    def decoded(topic: str) -> list[Any]:
        cls = message_class(types[topic])
        return [deserialize_message(m, cls) for m in raw[topic]]

    def cell(text: str) -> float:
        return float(text) if text else math.nan

    clock = [m.clock.sec + m.clock.nanosec * 1e-9 for m in decoded('/clock')]
    assert [float(r['t_s']) for r in rows] == clock
    store = get_typestore(Stores.ROS2_JAZZY)
    checked = set()
    for topic in tap.raw:
        msgtype = types[topic]
        if topic == '/clock':
            continue
        if msgtype in ('std_msgs/msg/Float64', 'std_msgs/msg/UInt64'):
            msgs = decoded(topic)[: len(rows)]  # per sample: message i is row i
            got = [cell(r[topic]) for r in rows[: len(msgs)]]
            np.testing.assert_array_equal(got, [m.data for m in msgs], err_msg=topic)
        elif msgtype == 'std_msgs/msg/Float64MultiArray':
            msgs = decoded(topic)[: len(rows)]
            names = [
                f'{topic}.{d.label}' if d.size == 1 else f'{topic}.{d.label}[{i}]'
                for d in msgs[0].layout.dim
                for i in range(d.size)
            ]
            got_rows = [[cell(r[n]) for n in names] for r in rows[: len(msgs)]]
            np.testing.assert_array_equal(got_rows, [list(m.data) for m in msgs], err_msg=topic)
        elif msgtype == 'std_msgs/msg/String':
            cells = [json.loads(r[topic]) for r in rows if r[topic]]
            assert [s for c in cells for s in c] == [m.data for m in decoded(topic)], topic
        else:  # DiagnosticArray, ParameterEvent: JSON objects of their fields
            exported = [m for r in rows if r[topic] for m in json.loads(r[topic])]
            expected = [
                json.loads(json.dumps(message_dict(store.deserialize_cdr(m, msgtype))))
                for m in raw[topic]
            ]
            assert exported == expected, topic
            # and rclpy's decoding agrees on the fields the report uses
            if msgtype == 'rcl_interfaces/msg/ParameterEvent':
                changed = [[p.name for p in e.changed_parameters] for e in decoded(topic)]
                assert [[p['name'] for p in e['changed_parameters']] for e in exported] == changed
            else:
                statuses = [[s.message for s in a.status] for a in decoded(topic)]
                assert [[s['message'] for s in a['status']] for a in exported] == statuses
        checked.add(msgtype)
    retunes = {
        (e['node'], p['name'])
        for r in rows
        if r['/parameter_events']
        for e in json.loads(r['/parameter_events'])
        for p in e['changed_parameters']
    }
    assert retunes & {('/controller', 'n2'), ('/controller', 'C_c')}
    assert len(checked) == 6, checked


def test_report_equals_the_in_process_run(recorded: tuple[Path, Tapped, Any]) -> None:
    bag = recorded[0]
    report = report_bag(bag)
    reference = _stack()
    record = run_in_process(reference)
    n = reference.schedule.n_samples
    breaks = [e.sample for e in reference.schedule.events if e.target == 'plant' and e.sample < n]
    expected = segment_metrics(record.y[:n], record.w[:n], record.u[:n], 8.0, breaks=breaks)
    assert len(report.segments) == len(expected) >= 3
    for got, want in zip(report.segments, expected, strict=True):
        for key, value in want.as_dict().items():
            other = got.as_dict()[key]
            if isinstance(value, float) and math.isnan(value):
                assert math.isnan(float(str(other))), key
            elif isinstance(value, str):
                assert other == value, key
            else:
                assert other == pytest.approx(value, rel=1e-9, abs=1e-9), key
    pe = np.asarray(record.prediction_error[:n])
    assert report.estimator['prediction_error_variance'] == pytest.approx(np.var(pe), rel=1e-9)
    # the run info and the end snapshot: scenario file, version, the supervisor's retunes
    assert report.run_info['scenario_file'] == str(SCENARIO)
    assert 'stirred tank heater' in report.run_info['scenario']
    changed = {(c['node'], c['parameter']) for c in report.parameter_changes}
    tuned = {(t['node'], t['parameter']) for t in report.tuning}
    assert tuned and tuned <= changed
    assert [d['sample'] for d in report.decisions][:2] == [70, 79]


def test_the_in_process_bag_reports_the_same(
    recorded: tuple[Path, Tapped, Any], tmp_path: Path
) -> None:
    """Issue 15 item 8, with a scenario event in the run (the inlet flow at 750 s): the
    in-process bag of the same run has the node stack's topics and ``bag report`` prints the
    same for it (segments, health, decisions with reasons, the tuning history of every node)."""
    from gpc_ros.bag.report import render
    from gpc_ros.bag.write import write_record

    bag = recorded[0]
    params = load_params_file(SCENARIO)
    params['scenario']['duration_s'] = DURATION_S
    stack = build_stack(params)
    initial = stack.plant.reset()
    local = write_record(
        run_in_process(build_stack(params)), tmp_path / 'local', params=params,
        initial=initial, topics=stack.topics,
    )  # fmt: skip
    node_only = {'/diagnostics'}  # the nodes' own reports
    assert set(read_bag(bag).available) - node_only == set(read_bag(local).available)
    ours, theirs = (render(report_bag(path)).split('\n', 1)[1] for path in (local, bag))
    assert ours == theirs
    assert '/plant inlet_flow_cm3_s = 66.0' in ours and 'vs target' in ours
