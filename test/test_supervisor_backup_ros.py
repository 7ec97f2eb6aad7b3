"""The backup PI of the operations supervisor over real DDS (separate processes, loopback).

The controller node hosts the supervised controller (``backup.enabled``); the supervisor node
switches it through the controller's parameter ``active`` and reads the model report
``controller/supervised``. Each run is compared with the in-process run of the same params
sample for sample (test_supervisor_backup.py has the in-process properties).
"""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip('rclpy')

from rcl_interfaces.msg import ParameterEvent
from ros_helpers import FakeNode, observer, process_group
from stack_ros import StackRecording, start_stack, wait_finished
from std_msgs.msg import Float64, Float64MultiArray, String, UInt64
from test_supervisor_backup import ROHRS, _stable_params

from gpc_ros.nodes.collectors import IndexedCollector
from gpc_ros.nodes.messages import array_parts
from gpc_ros.nodes.qos import lockstep_qos
from gpc_ros.scenario.layouts import PERFORMANCE_LABELS
from gpc_ros.scenario.params_files import load_params_file
from gpc_ros.scenario.stack import build_stack, run_in_process


def test_two_topics_stamped_by_one_ack_both_pair_with_it() -> None:
    """``u`` and ``controller/supervised`` are both stamped by ``controller/done``; each must
    pair with the ack whatever the arrival order (the ack first, then both)."""
    node = FakeNode()
    got: list[tuple[int, dict[str, Any]]] = []
    IndexedCollector(
        node,  # type: ignore[arg-type]
        {'u': Float64, 'report': Float64},
        lambda t, values: got.append((t, values)),
        stamps={'u': 'controller/done', 'report': 'controller/done'},
    )

    def send(topic: str, seq: int, value: Any) -> None:
        info = {'publication_sequence_number': seq, 'source_timestamp': seq}
        node.callbacks[topic](value, info)

    for seq, t in ((1, 0), (2, 1)):
        send('controller/done', seq, UInt64(data=t))
        send('u', seq, Float64(data=10.0 + t))
        send('report', seq, Float64(data=20.0 + t))
    send('report', 3, Float64(data=22.0))  # the other order: a report before its ack
    send('controller/done', 3, UInt64(data=2))
    send('u', 3, Float64(data=12.0))
    assert got == [(t, {'u': 10.0 + t, 'report': 20.0 + t}) for t in range(3)]


class _Topics:
    """Decisions, performance and the controller's parameter events, seen by the observer."""

    def __init__(self, obs: Any) -> None:
        self.lock = threading.Lock()
        self.decisions: list[str] = []
        self.performance: list[dict[str, list[float]]] = []
        self.reports: list[dict[str, list[float]]] = []
        self.changes: list[tuple[str, object]] = []
        node = obs.node
        node.create_subscription(String, 'supervisor/decision', self._decision, 1000)
        node.create_subscription(
            Float64MultiArray, 'supervisor/performance', self._performance, lockstep_qos()
        )
        node.create_subscription(
            Float64MultiArray, 'controller/supervised', self._report, lockstep_qos()
        )
        node.create_subscription(ParameterEvent, '/parameter_events', self._event, 1000)

    def _decision(self, msg: String) -> None:
        with self.lock:
            self.decisions.append(msg.data)

    def _performance(self, msg: Float64MultiArray) -> None:
        with self.lock:
            self.performance.append(array_parts(msg))

    def _report(self, msg: Float64MultiArray) -> None:
        with self.lock:
            self.reports.append(array_parts(msg))

    def _event(self, msg: ParameterEvent) -> None:
        if msg.node != '/controller':
            return
        with self.lock:
            for p in msg.changed_parameters:
                value = p.value.string_value if p.name == 'active' else p.value.integer_value
                self.changes.append((p.name, value))


def _run(
    params: dict[str, dict[str, object]], samples: int, domain: int, tmp_path: Path
) -> tuple[StackRecording, _Topics, Any]:
    with observer(domain) as obs, process_group(domain, tmp_path) as group:
        rec = StackRecording(obs, model=False)
        topics = _Topics(obs)
        observed = {
            'supervisor/decision': 'supervisor',
            'supervisor/performance': 'supervisor',
            'controller/supervised': 'controller',
        }
        stack = start_stack(group, params, tmp_path, observed=observed)
        stats = wait_finished(rec, samples, group, 120.0)
        assert stats['timeouts'] == '0', group.outputs()
        for process in group.processes:  # SIGINT: every node exits cleanly
            os.kill(process.pid, signal.SIGINT)
        for process in group.processes:
            assert process.popen.wait(timeout=10) == 0, process.output()
    return rec, topics, stack


def test_rohrs_backup_over_dds_equals_in_process(ros_domain_id: int, tmp_path: Path) -> None:
    """Rohrs' process F destabilised (reduced model, C_c = 1, N2 = 10): over DDS the
    supervisor detects, detunes N2 to 20, switches the controller node to its backup PI,
    returns once and falls back, as in-process, sample for sample; the output stays in the
    band of test_supervisor_backup (caught before |w - y| > 1, within 1.5 from the switch on,
    within 0.01 over the last 10 s)."""
    params = load_params_file(ROHRS)
    ref_stack = build_stack(params)
    ref = run_in_process(ref_stack)
    samples = ref.y.size
    rec, topics, _ = _run(params, samples, ros_domain_id, tmp_path)
    y = np.array(rec.values['y'][:samples])
    u = np.array(rec.values['u'][:samples])
    np.testing.assert_allclose(y, ref.y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(u, ref.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.values['u_applied'][1:], ref.u_applied[:-1], atol=1e-9)
    # every decision published with its reason, as the in-process supervisor logged them
    sup = ref_stack.supervisor
    assert sup is not None
    expected = [f'{d.sample} {d.kind}: {d.reason} {dict(d.changes)}' for d in sup.decisions]
    assert topics.decisions == expected
    # each switch a real parameter change of the controller node, in order
    assert topics.changes == [
        ('n2', 20),
        ('active', 'backup'),
        ('active', 'adaptive'),
        (
            'active',
            'backup',
        ),
    ]
    # the model report and the performance message say which controller is active, per sample
    backup = [p['backup'][0] for p in topics.performance[:samples]]
    ref_active = np.zeros(samples)
    for t, active in ref_stack.controller.switches:
        ref_active[t:] = 1.0 if active == 'backup' else 0.0
    np.testing.assert_array_equal([r['backup'][0] for r in topics.reports[:samples]], ref_active)
    assert len(backup) == samples and backup[-1] == 1.0
    assert PERFORMANCE_LABELS[10] == 'backup'
    # the band, measured on what went over DDS
    e = np.abs(ref.w - y)
    first = sup.decisions[0].sample
    assert e[: first + 1].max() <= 1.0 + 1e-9
    assert e[ref_stack.controller.switches[0][0] :].max() <= 1.5
    assert e[-100:].max() < 0.01


def test_operator_switches_over_dds_equal_in_process(ros_domain_id: int, tmp_path: Path) -> None:
    """The scenario node sets ``active`` on the controller (to the PI one sample after the
    setpoint step, back at 120 s), no supervisor: the same u as in-process (bumpless there)."""
    params = _stable_params(start_from='current')
    ref = run_in_process(build_stack(params))
    samples = ref.y.size
    rec, topics, _ = _run(params, samples, ros_domain_id, tmp_path)
    np.testing.assert_allclose(rec.values['y'][:samples], ref.y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rec.values['u'][:samples], ref.u, rtol=0, atol=1e-9)
    assert topics.changes == [('active', 'backup'), ('active', 'adaptive')]
    flags = [r['backup'][0] for r in topics.reports[:samples]]
    assert flags == [1.0 if 6 <= t < 120 else 0.0 for t in range(samples)]
