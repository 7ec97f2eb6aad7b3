"""Run the node stack as separate processes and collect its per-sample topics (test helper)."""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ros_helpers import Observer, ProcessGroup, wait_until
from std_msgs.msg import Float64, Float64MultiArray

from gpc_ros.nodes.lockstep import array_parts, diagnostics_qos, lockstep_qos
from gpc_ros.nodes.param_tools import params_document
from gpc_ros.stack import NODE_NAMES, Stack, build_stack, handshake_parameters

MODULES = {name: f'gpc_ros.nodes.{name}_node' for name in NODE_NAMES}


def write_params(params: Mapping[str, Mapping[str, object]], path: Path) -> Path:
    """A params file of ``{node: {dotted name: value}}`` (nested as ROS expects)."""
    document: dict[str, Any] = {}
    for node, values in params.items():
        document.update(params_document(node, dict(values)))
    path.write_text(yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    return path


class StackRecording:
    """Per-sample values of y, u, u_applied and model, plus the plant's diagnostics."""

    def __init__(self, obs: Observer, *, model: bool) -> None:
        self.lock = threading.Lock()
        self.values: dict[str, list[Any]] = {'y': [], 'u': [], 'u_applied': [], 'model': []}
        self.diagnostics: list[DiagnosticStatus] = []
        for topic in ('y', 'u', 'u_applied'):
            obs.node.create_subscription(Float64, topic, self._receiver(topic), lockstep_qos())
        if model:
            obs.node.create_subscription(
                Float64MultiArray, 'model', self._on_model, lockstep_qos()
            )
        obs.node.create_subscription(
            DiagnosticArray, '/diagnostics', self._on_diag, diagnostics_qos()
        )

    def _receiver(self, topic: str) -> Any:
        def receive(msg: Float64) -> None:
            with self.lock:
                self.values[topic].append(msg.data)

        return receive

    def _on_model(self, msg: Float64MultiArray) -> None:
        parts = array_parts(msg)
        with self.lock:
            self.values['model'].append((tuple(parts['a']), tuple(parts['b'])))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self.lock:
            self.diagnostics.extend(msg.status)

    def finished(self) -> dict[str, str] | None:
        with self.lock:
            for status in self.diagnostics:
                if status.level == DiagnosticStatus.OK and status.message.startswith('finished'):
                    return {kv.key: kv.value for kv in status.values}
        return None

    def warnings(self) -> list[DiagnosticStatus]:
        with self.lock:
            return [s for s in self.diagnostics if s.level == DiagnosticStatus.WARN]


def start_stack(
    group: ProcessGroup,
    params: Mapping[str, Mapping[str, object]],
    workdir: Path,
    *,
    observers: int = 1,
    recorder: bool = False,
    plant_extra: Mapping[str, object] | None = None,
) -> Stack:
    """Start every node of the stack with one params file; returns the (unrun) in-process stack."""
    stack = build_stack(params)
    full = {name: dict(values) for name, values in params.items()}
    for node, values in handshake_parameters(
        stack, observers=observers, recorder=recorder
    ).items():
        full.setdefault(node, {}).update(values)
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
