# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""The message floor of a node graph: its lock-step rate with no computation at all.

Every node of a graph (:data:`GRAPHS`) is a bare rclpy node that counts the messages on each
of its input topics and, once every input has its message of sample ``k`` (``previous``
inputs: of ``k - 1``), publishes one message on each of its output topics; the plant starts
sample ``k + 1`` when its inputs of sample ``k`` are in. Same message types and sizes, QoS
(:func:`gpc_ros.nodes.qos.lockstep_qos`), executor and processes as the node stack, so the
rate is an upper bound for any implementation of that topic graph on this machine: what the
messages alone cost.

Graphs:

- ``stack``: the topics, readers and acknowledgements of the demo stack as it runs
  (:func:`gpc_ros.scenario.stack.stack_topics`, the handshake of
  :func:`gpc_ros.scenario.handshake.lockstep_parameters`);
- ``issue``: only the topics the node-stack issue names for these nodes (no acknowledgements,
  no ``plant/signals``): ``y``, ``u_applied``, ``/clock``, ``model``, ``prediction_error``,
  ``estimator/health``, ``u``, ``controller/diagnostics``, ``setpoint``,
  ``supervisor/performance``, every one recorded; the controller waits for the supervisor's
  sample ``k - 1`` (its retune) instead of the plant waiting for it;
- ``echo``: plant and controller, ``y`` and ``u`` only (the echo loop's graph).

Run: ``python benchmarks/graph_floor.py GRAPH [--single-process] [--samples N]`` (with
``ROS_DOMAIN_ID``, ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``ROS_LOG_DIR`` set); it
prints the samples/s. ``bench_stack.py`` runs it beside the stack.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PLANT = 'plant'
RECORDER = 'recorder'


@dataclass(frozen=True)
class NodeSpec:
    """One node: the topics it reads (and waits for), and the topics it writes per sample."""

    outputs: Mapping[str, str]
    """topic -> message: ``f64``, ``u64``, ``clock`` or ``array:S1,S2,...`` (Float64MultiArray,
    one labelled dimension of each size, the layout of
    :func:`gpc_ros.nodes.messages.float_array`)."""
    inputs: Sequence[str] = ()
    """Topics whose message of sample k the node waits for."""
    previous: Sequence[str] = ()
    """Topics whose message of sample k - 1 the node waits for (none for k = 0)."""
    reads: Sequence[str] = field(default=())
    """Topics read without waiting (the recorder: every topic)."""


def _with_recorder(nodes: dict[str, NodeSpec]) -> dict[str, NodeSpec]:
    topics = [t for spec in nodes.values() for t in spec.outputs]
    return {**nodes, RECORDER: NodeSpec(outputs={}, reads=tuple(dict.fromkeys(topics)))}


# The demo (params/demo_stirred_tank.yaml): model na = 2, nb = 1, RLS (a: 2, b: 2, c: 0,
# accepted: 1); the layouts of gpc_ros.scenario.stack (DIAGNOSTICS_LABELS, PERFORMANCE_LABELS,
# ...).
GRAPHS: dict[str, dict[str, NodeSpec]] = {
    'stack': _with_recorder(
        {
            PLANT: NodeSpec(
                outputs={
                    '/clock': 'clock',
                    'y': 'f64',
                    'u_applied': 'f64',
                    'plant/signals': 'array:1,1,1',
                },
                inputs=(
                    'u',
                    'controller/done',
                    'estimator/done',
                    'supervisor/done',
                    'scenario/done',
                ),
            ),
            'scenario': NodeSpec(
                outputs={'setpoint': 'f64', 'scenario/done': 'u64'}, inputs=('/clock',)
            ),
            'estimator': NodeSpec(
                outputs={
                    'model': 'array:2,2,0,1',
                    'estimator/done': 'u64',
                    'prediction_error': 'f64',
                    'estimator/health': 'array:1,1,1,1',
                },
                inputs=('y', 'u_applied', 'setpoint', 'scenario/done'),
            ),
            'controller': NodeSpec(
                outputs={
                    'u': 'f64',
                    'controller/done': 'u64',
                    'controller/diagnostics': 'array:1,1,1,1,1,1,1,1,1',
                },
                inputs=('y', 'u_applied', 'setpoint', 'scenario/done', 'model', 'estimator/done'),
            ),
            'supervisor': NodeSpec(
                outputs={
                    'supervisor/performance': 'array:' + ','.join('1' * 12),
                    'supervisor/done': 'u64',
                },
                # the model the controller takes, for the supervisor's reach judgement
                inputs=(
                    'y',
                    'u',
                    'controller/done',
                    'setpoint',
                    'scenario/done',
                    'model',
                    'estimator/done',
                ),
            ),
        }
    ),
    'issue': _with_recorder(
        {
            PLANT: NodeSpec(
                outputs={'/clock': 'clock', 'y': 'f64', 'u_applied': 'f64'}, inputs=('u',)
            ),
            'scenario': NodeSpec(outputs={'setpoint': 'f64'}, inputs=('/clock',)),
            'estimator': NodeSpec(
                outputs={
                    'model': 'array:2,2,0,1',
                    'prediction_error': 'f64',
                    'estimator/health': 'array:1,1,1,1',
                },
                inputs=('y', 'u_applied', 'setpoint'),
            ),
            'controller': NodeSpec(
                outputs={'u': 'f64', 'controller/diagnostics': 'array:1,1,1,1,1,1,1,1,1'},
                inputs=('y', 'u_applied', 'setpoint', 'model'),
                previous=('supervisor/performance',),
            ),
            'supervisor': NodeSpec(
                outputs={'supervisor/performance': 'array:' + ','.join('1' * 12)},
                inputs=('y', 'u', 'setpoint'),
            ),
        }
    ),
    'echo': {
        PLANT: NodeSpec(outputs={'y': 'f64'}, inputs=('u',)),
        'controller': NodeSpec(outputs={'u': 'f64'}, inputs=('y',)),
    },
}


def readers(graph: Mapping[str, NodeSpec], topic: str) -> int:
    """How many nodes of ``graph`` read ``topic``."""
    return sum(topic in (*s.inputs, *s.previous, *s.reads) for s in graph.values())


def _message(kind: str) -> tuple[type, Any]:
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64, Float64MultiArray, UInt64

    from gpc_ros.nodes.messages import float_array

    if kind == 'f64':
        return Float64, Float64(data=1.0)
    if kind == 'u64':
        return UInt64, UInt64(data=1)
    if kind == 'clock':
        return Clock, Clock()
    sizes = [int(n) for n in kind.partition(':')[2].split(',')]
    return Float64MultiArray, float_array([(f'd{i}', [0.5] * n) for i, n in enumerate(sizes)])


def _type_of(graph: Mapping[str, NodeSpec], topic: str) -> type:
    for spec in graph.values():
        if topic in spec.outputs:
            return _message(spec.outputs[topic])[0]
    msg = f'topic {topic!r}: no node of the graph writes it'
    raise ValueError(msg)


class FloorNode:
    """One node of a graph on an rclpy node (see the module docstring)."""

    def __init__(
        self, name: str, graph: Mapping[str, NodeSpec], samples: int, namespace: str = ''
    ) -> None:
        from rclpy.node import Node

        from gpc_ros.nodes.qos import lockstep_qos

        self.name, self.graph, self.samples = name, graph, samples
        self.spec = graph[name]
        self.node = Node(f'floor_{name.replace("/", "_")}', namespace=namespace or None)
        qos = lockstep_qos()
        self.pubs = []
        for topic, kind in self.spec.outputs.items():
            msg_type, msg = _message(kind)
            self.pubs.append((topic, self.node.create_publisher(msg_type, topic, qos), msg))
        self.counts: dict[str, int] = {}
        self.subs = []
        for topic in dict.fromkeys((*self.spec.inputs, *self.spec.previous, *self.spec.reads)):
            self.counts[topic] = 0
            self.subs.append(
                self.node.create_subscription(
                    _type_of(graph, topic), topic, self._counter(topic), qos
                )
            )
        self.sample = 0
        """The next sample this node answers (the plant: the sample whose inputs it awaits)."""
        self.started_at = self.finished_at = 0.0
        self.ready = False
        self._ready_pub: Any = None

    def _counter(self, topic: str) -> Any:
        answers = bool(self.spec.inputs)  # the recorder only reads

        def receive(_msg: Any) -> None:
            self.counts[topic] += 1
            if self.ready and answers:
                self._answer()

        return receive

    def matched(self) -> bool:
        """Every reader has a writer and every writer all the graph's readers of its topic."""
        if any(sub.get_publisher_count() == 0 for sub in self.subs):
            return False
        return all(
            pub.get_subscription_count() >= readers(self.graph, t) for t, pub, _ in self.pubs
        )

    def mark_ready(self) -> None:
        from std_msgs.msg import UInt64

        self.ready = True
        self._ready_pub = self.node.create_publisher(UInt64, f'floor_ready/{self.name}', 1)

    def _complete(self, k: int) -> bool:
        return all(self.counts[t] > k for t in self.spec.inputs) and (
            k == 0 or all(self.counts[t] >= k for t in self.spec.previous)
        )

    def _answer(self) -> None:
        if self.name == PLANT:
            while self.sample < self.samples and self._complete(self.sample):
                self.sample += 1
                if self.sample == self.samples:
                    self.finished_at = time.perf_counter()
                    return
                self.publish()
            return
        while self._complete(self.sample):
            self.publish()
            self.sample += 1

    def publish(self) -> None:
        for _, pub, msg in self.pubs:
            pub.publish(msg)

    def start(self) -> None:
        """The plant: publish sample 0."""
        self.started_at = time.perf_counter()
        self.publish()


def _spin_until(executor: Any, done: Any, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > end:
            return False
        executor.spin_once(0.01)
    return True


def run_nodes(
    names: Sequence[str], graph_name: str, samples: int, timeout_s: float = 120.0
) -> float:
    """Host ``names`` of the graph in this process; with the plant among them, return its
    samples/s (0.0 for the others, which return when the plant's ready topic goes away)."""
    import rclpy
    from rclpy.utilities import try_shutdown

    from gpc_ros.nodes.common import make_executor

    graph = GRAPHS[graph_name]
    rclpy.init()
    try:
        executor = make_executor()
        nodes = [FloorNode(name, graph, samples) for name in names]
        for n in nodes:
            executor.add_node(n.node)
        probe = nodes[0].node
        others = [n for n in graph if n != PLANT]

        def all_ready() -> bool:
            for n in nodes:
                if not n.ready and n.name != PLANT and n.matched():
                    n.mark_ready()
            if PLANT not in names:
                return False
            plant = next(n for n in nodes if n.name == PLANT)
            peers = all(probe.count_publishers(f'floor_ready/{o}') > 0 for o in others)
            return peers and plant.matched()

        if PLANT not in names:  # a responder process: answer until the plant goes away
            seen_plant = False
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                all_ready()
                executor.spin_once(0.01)
                there = probe.count_publishers('floor_ready_plant') > 0
                seen_plant |= there
                if seen_plant and not there:
                    break
            return 0.0
        from std_msgs.msg import UInt64

        if not _spin_until(executor, all_ready, 60.0):
            msg = 'graph floor: the nodes never matched'
            raise RuntimeError(msg)
        marker = probe.create_publisher(UInt64, 'floor_ready_plant', 1)
        plant = next(n for n in nodes if n.name == PLANT)
        plant.ready = True
        time.sleep(0.2)  # the responders see the marker; sample 0 waits for nobody else
        plant.start()
        if not _spin_until(executor, lambda: plant.finished_at > 0.0, timeout_s):
            msg = f'graph floor: stalled at sample {plant.sample} of {samples}'
            raise RuntimeError(msg)
        probe.destroy_publisher(marker)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(0.01)
        return samples / (plant.finished_at - plant.started_at)
    finally:
        try_shutdown()


def measure(graph_name: str, *, single_process: bool, samples: int = 3000) -> float:
    """Samples/s of the graph's floor: its nodes in separate processes or in one (a child
    process either way, so the caller's rclpy state plays no part)."""
    graph = GRAPHS[graph_name]
    env = dict(os.environ)
    env.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='gpc_floor_log_'))
    here = str(Path(__file__).resolve())

    def argv(names: Sequence[str]) -> list[str]:
        return [sys.executable, here, graph_name, '--nodes', ','.join(names), '--samples',
                str(samples)]  # fmt: skip

    others = [name for name in graph if name != PLANT]
    procs = [] if single_process else [subprocess.Popen(argv([name]), env=env) for name in others]
    hosted = [PLANT, *others] if single_process else [PLANT]
    try:
        out = subprocess.run(
            argv(hosted), env=env, check=True, capture_output=True, text=True, timeout=300
        )
        return float(json.loads(out.stdout.strip().splitlines()[-1])['samples_per_s'])
    finally:
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('graph', choices=sorted(GRAPHS))
    parser.add_argument('--single-process', action='store_true')
    parser.add_argument('--samples', type=int, default=3000)
    parser.add_argument('--nodes', help=argparse.SUPPRESS)  # the nodes of one child process
    args = parser.parse_args(argv)
    if args.samples < 2:
        parser.error(f'--samples: at least 2, got {args.samples}')
    if args.nodes:
        names = args.nodes.split(',')
        rate = run_nodes(names, args.graph, args.samples)
        if PLANT in names:
            print(json.dumps({'samples_per_s': rate}))
        return 0
    rate = measure(args.graph, single_process=args.single_process, samples=args.samples)
    where = 'single process' if args.single_process else 'separate processes'
    print(f'{args.graph} floor ({where}): {rate:.0f} samples/s')
    return 0


if __name__ == '__main__':
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
