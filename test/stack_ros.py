"""Run the node stack as separate processes and collect its per-sample topics (test helper)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from ros_helpers import Observer, ProcessGroup, Recording, wait_until
from std_msgs.msg import Float64MultiArray

from gpc_ros.nodes.messages import array_parts
from gpc_ros.nodes.param_tools import params_document
from gpc_ros.nodes.qos import lockstep_qos
from gpc_ros.scenario.handshake import handshake_parameters
from gpc_ros.scenario.params_files import NODE_NAMES
from gpc_ros.scenario.stack import Stack, build_stack

MODULES = {name: f'gpc_ros.nodes.{name}_node' for name in NODE_NAMES}


def write_params(params: Mapping[str, Mapping[str, object]], path: Path) -> Path:
    """A params file of ``{node: {dotted name: value}}`` (nested as ROS expects)."""
    document: dict[str, Any] = {}
    for node, values in params.items():
        document.update(params_document(node, dict(values)))
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    return path


class StackRecording(Recording):
    """Per-sample values of y, u, u_applied and model, plus the plant's diagnostics."""

    def __init__(self, obs: Observer, *, model: bool) -> None:
        super().__init__(obs, ('y', 'u', 'u_applied'))
        self.values['model'] = []
        if model:
            obs.node.create_subscription(
                Float64MultiArray, 'model', self._on_model, lockstep_qos()
            )

    def _on_model(self, msg: Float64MultiArray) -> None:
        parts = array_parts(msg)
        with self.lock:
            self.values['model'].append((tuple(parts['a']), tuple(parts['b'])))


def start_stack(
    group: ProcessGroup,
    params: Mapping[str, Mapping[str, object]],
    workdir: Path,
    *,
    observers: int = 1,
    recorder: bool = False,
    plant_extra: Mapping[str, object] | None = None,
    observed: Mapping[str, str] | None = None,
) -> Stack:
    """Start every node of the stack with one params file; returns the (unrun) in-process stack.

    ``observed``: more topics the test's observer reads, by topic -> writing node: that node's
    start-up handshake waits for one more reader of each (so the observer misses nothing);
    a node the stack does not have is left out."""
    stack = build_stack(params)
    full = {name: dict(values) for name, values in params.items()}
    for node, values in handshake_parameters(
        stack, observers=observers, recorder=recorder
    ).items():
        full.setdefault(node, {}).update(values)
    for topic, node in (observed or {}).items():
        if node not in full:  # not in this stack
            continue
        current = full[node].get('handshake.subscribers', [])
        assert isinstance(current, list | tuple), current
        entries = dict(str(e).rpartition(':')[::2] for e in current)
        entries[topic] = str(int(entries.get(topic, '0')) + 1)
        full[node]['handshake.subscribers'] = [f'{t}:{n}' for t, n in entries.items()]
    full['plant'].update({'lockstep.timeout_s': 5.0, **(plant_extra or {})})
    path = write_params(full, workdir / 'run_params.yaml')
    for name in NODE_NAMES:
        if name == 'estimator' and stack.estimator is None:
            continue
        if name == 'supervisor' and stack.supervisor is None:
            continue
        group.start_module(name, MODULES[name], '--ros-args', '--params-file', str(path))
    return stack


def wait_finished(
    rec: StackRecording, n: int, group: ProcessGroup, timeout_s: float
) -> dict[str, str]:
    start = time.monotonic()
    try:
        wait_until(lambda: rec.finished() is not None, timeout_s, 'the plant to finish')
        wait_until(lambda: len(rec.values['u']) >= n, 5.0, 'the last u')
    except BaseException:
        print(group.outputs())
        raise
    stats = rec.finished()
    assert stats is not None
    stats['wall_s'] = repr(time.monotonic() - start)
    return stats
