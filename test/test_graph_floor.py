"""The message-floor benchmark's graphs match the node stack they stand for."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.graph_floor import GRAPHS, PLANT, RECORDER, _message, readers
from gpc_ros.scenario.handshake import handshake_parameters
from gpc_ros.scenario.layouts import DIAGNOSTICS_LABELS
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / 'params' / 'demo_stirred_tank.yaml'
FLOOR = ROOT / 'benchmarks' / 'graph_floor.py'


def _demo_handshake() -> tuple[tuple[str, ...], dict[str, dict[str, object]]]:
    stack = build_stack(load_params_file(DEMO))
    return stack.topics, handshake_parameters(stack, recorder=True)


def test_stack_graph_has_every_per_sample_topic_of_the_demo() -> None:
    topics, _ = _demo_handshake()
    graph = GRAPHS['stack']
    written = {t for spec in graph.values() for t in spec.outputs}
    # supervisor/decision is published only when the supervisor decides (rare)
    assert written == set(topics) - {'supervisor/decision'}
    assert set(graph[RECORDER].reads) == written


def test_stack_graph_reader_counts_are_the_handshake_counts() -> None:
    _, params = _demo_handshake()
    graph = GRAPHS['stack']
    plant = params['plant']
    ack_topics, waits = plant['lockstep.ack_topics'], plant['lockstep.wait_for_subscribers']
    assert isinstance(ack_topics, list) and isinstance(waits, list)
    acks = {str(t) for t in ack_topics} | {'controller/done'}
    entries = [str(e) for e in waits]
    for node in ('controller', 'estimator', 'scenario'):
        counts = params[node]['handshake.subscribers']
        assert isinstance(counts, list)
        entries += [str(e) for e in counts]
    checked = 0
    for entry in entries:
        topic, _, count = entry.rpartition(':')
        if topic in acks:  # the plant only checks that an ack has a reader: a minimum
            assert readers(graph, topic) >= int(count), topic
        else:
            assert readers(graph, topic) == int(count), topic
            checked += 1
    assert checked >= 7
    # what the plant waits for per sample
    assert set(graph[PLANT].inputs) == {'u', *acks}


def test_floor_messages_have_the_stack_layouts() -> None:
    spec = GRAPHS['stack']['controller'].outputs['controller/diagnostics']
    _, msg = _message(spec)
    assert len(msg.layout.dim) == len(msg.data) == len(DIAGNOSTICS_LABELS)


@pytest.mark.parametrize('name', sorted(GRAPHS))
def test_every_input_of_a_graph_is_written_by_one_of_its_nodes(name: str) -> None:
    graph = GRAPHS[name]
    written = [t for spec in graph.values() for t in spec.outputs]
    assert len(written) == len(set(written))
    for spec in graph.values():
        assert set(spec.inputs) | set(spec.previous) | set(spec.reads) <= set(written)


@pytest.mark.parametrize('mode', ['separate', 'single'])
def test_stack_floor_runs_to_its_end_over_dds(ros_domain_id: int, mode: str) -> None:
    # Every node answers every sample: a lost or extra message would stall the plant (an error).
    argv = [sys.executable, str(FLOOR), 'stack', '--samples', '200']
    if mode == 'single':
        argv.append('--single-process')
    out = subprocess.run(argv, capture_output=True, text=True, timeout=180, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    match = re.search(
        r'floor \((?:single process|separate processes)\): (\d+) samples/s', out.stdout
    )
    assert match, out.stdout
    assert int(match.group(1)) > 0
