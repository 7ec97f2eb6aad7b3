# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Supervisor node: the performance supervisor/tuner of thesis chapter 10.

Parameters: ``enabled`` (read-only; when false the node idles and publishes nothing),
``controller_node`` (read-only, default ``controller``: the node it tunes),
``disturbance_samples`` (read-only: the samples of the scenario's plant events, where the
instability monitor restarts its trend; ``gpc-ros run`` sets them) and the
:class:`gpc_ros.supervision.config.SupervisorConfig` fields (``servo_knob``, ``na``,
``sample_time_s``
read-only).

At start it reads the controller's parameters through its parameter service (the knobs start
from the controller's live config). Per sample ``t`` it takes ``setpoint`` (w(t)), ``y``
(y(t)) and ``u`` (u(t), stamped by ``controller/done``), calls ``observe``; the changes it
returns are set on the controller through the controller's SetParameters service (atomically,
so every change is a real parameter change on ``/parameter_events``), and only after the
response does it publish ``supervisor/performance``
(:func:`gpc_ros.scenario.layouts.performance_parts`),
``supervisor/decision`` (std_msgs/String, one message per new decision:
``'<sample> <kind>: <reason> {changes}'``, :func:`gpc_ros.scenario.layouts.decision_text`) and
the ack ``supervisor/done`` (data = t).

With the backup PI (``backup: true``; the controller must have ``backup.enabled``), the
decision to switch is the change ``active: backup`` on the controller, and the node also takes
``controller/supervised`` (stamped by ``controller/done``): the model the adaptive controller
was given and whether its design is stable, handed to ``Supervisor.observe_model`` before
``observe`` as the in-process :class:`gpc_ros.supervision.supervised.SupervisedController` does;
the
return to adaptive control (``active: adaptive``) is decided from it. Without the backup PI it
takes the model the controller takes, to judge its targets on (the knob's reach) and for the
prediction RMS, as the in-process loop hands it: ``model`` (stamped by ``estimator/done``; the
accepted ones) when adaptive, ``plant/true_model`` with ``model_from_plant``, the fixed
``model_A``/``model_B`` once at start (:func:`gpc_ros.scenario.stack.supervisor_model_topic`).

A restarted controller comes up with its configured parameters, not with what the supervisor
had set (``active: backup``, a detuned ``n2``, ...), while the supervisor still acts on its
own state. So the node keeps every setting it has applied, and when the writer of ``u``
restarts (its sequence numbers begin again) it sets them all again, together with that
sample's own changes: they apply from the sample after the first one the new controller
answered. It publishes the decision ``'<sample> reassert: ...'`` and logs a warning.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from std_msgs.msg import Float64, Float64MultiArray, String, UInt64

from gpc_ros.core.settings import field_specs
from gpc_ros.nodes.backup_link import TOPIC as SUPERVISED_TOPIC
from gpc_ros.nodes.collectors import IndexedCollector
from gpc_ros.nodes.common import import_now, run_node
from gpc_ros.nodes.gates import HandshakeConfig, ReadyGate
from gpc_ros.nodes.messages import array_parts, create_sample_publisher, float_array
from gpc_ros.nodes.param_tools import to_python
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.scenario.layouts import (
    decision_text,
    model_from_parts,
    parameter_values,
    performance_parts,
)
from gpc_ros.scenario.plant import node_metadata
from gpc_ros.scenario.stack import (
    SUPERVISOR_DEFAULT,
    SupervisorSettings,
    controller_config,
    controller_settings,
    supervisor_model_topic,
)
from gpc_ros.supervision.backup import apply_report
from gpc_ros.supervision.config import SupervisorConfig
from gpc_ros.supervision.supervisor import Supervisor

FETCH_RETRY_S = 2.0
"""A start-up read of the controller's parameters not answered within this is asked again. A
service response sent before the server has matched the client's response reader is dropped
(rmw: ``failed to send response (timeout): client will not receive response``, seen in the
controller's log under load), and the whole stack, waiting for this node's readers, would wait
for it forever."""

SERVICE_WAIT_S = 5.0
"""How long a change waits for the controller's parameter services (a restarted controller's
may be discovered after its first ``u``)."""


@dataclass(frozen=True, slots=True)
class SupervisorLink:
    """Which controller node the supervisor tunes, and where the scenario disturbs the plant."""

    controller_node: str = field(
        default='controller',
        metadata={'doc': 'node whose parameters the supervisor sets', 'read_only': True},
    )
    disturbance_samples: tuple[int, ...] = field(
        default=(),
        metadata={
            'doc': "samples at which the scenario changes the plant (its 'plant' events; "
            'gpc-ros run sets them): the instability monitor restarts its trend there, as a '
            'setpoint step restarts it (Supervisor.note_disturbance, as in the in-process loop)',
            'read_only': True,
        },
    )


class SupervisorNode(Node):
    """Observes every sample and retunes the controller through its parameters."""

    def __init__(self) -> None:
        super().__init__('supervisor')
        self.settings = ConfigParameters(self, SupervisorSettings()).config
        self.link = ConfigParameters(self, SupervisorLink()).config
        self._disturbances = frozenset(self.link.disturbance_samples)
        self.handshake = ConfigParameters(self, HandshakeConfig(), prefix='handshake.').config
        self.params = ConfigParameters(
            self,
            SUPERVISOR_DEFAULT,
            metadata=node_metadata('supervisor', SUPERVISOR_DEFAULT),
            on_change=self._retune,
        )
        self.supervisor: Supervisor | None = None
        self.controller_specs: dict[str, Any] = {}
        self._decisions = 0
        self.imposed: dict[str, object] = {}
        """Every controller setting this supervisor applied, the latest value of each."""
        self._controller_restarted = False
        self._unsent: tuple[int, Mapping[str, object], float] | None = None
        self.model_topic = ''
        if not self.settings.enabled:
            self.get_logger().info('supervisor disabled (enabled: false)')
            return
        target = self.link.controller_node
        if not target.startswith('/'):
            ns = self.get_namespace().rstrip('/')
            target = f'{ns}/{target}'
        self.client = AsyncParameterClient(self, target)
        self._asked_s: float | None = None
        self._request = 0  # the start-up read answered: only the newest request's
        self._wait = self.create_timer(0.05, self._fetch)

    def _ready(self) -> None:
        # the heavy imports the cores defer, done before the node is ready, not at the sample
        # that first needs them: the first curve fit (scipy.optimize), the monitor's first
        # noise floor (scipy.stats), the reach judgement's GPC designs (LAPACK)
        import_now('scipy.optimize', 'scipy.stats', 'scipy.linalg.lapack')
        self.done_pub = create_sample_publisher(self, UInt64, 'supervisor/done')

    def _retune(self, config: SupervisorConfig) -> None:
        if self.supervisor is not None:
            self.supervisor.retune(config)

    # -- start-up: read the controller's config ---------------------------------------------
    def _fetch(self) -> None:
        if not self.client.services_are_ready():
            return
        now = time.monotonic()
        if self._asked_s is not None:
            if now - self._asked_s < FETCH_RETRY_S:
                return
            self.get_logger().warning(
                f'no answer from the parameter service of {self.client.remote_node_name} '
                f'within {FETCH_RETRY_S:g} s (a response lost at start-up): asking again'
            )
        self._asked_s = now
        self._request += 1
        request = self._request
        self.client.list_parameters(callback=lambda f: self._listed(request, f))

    def _listed(self, request: int, future: Future) -> None:
        if request != self._request:
            return  # a late answer to a request asked again
        self._asked_s = time.monotonic()  # the second read has its own time to answer
        names = list(future.result().result.names)
        self.client.get_parameters(names, callback=lambda f: self._got(request, names, f))

    def _got(self, request: int, names: list[str], future: Future) -> None:
        if request != self._request:
            return
        self._wait.cancel()
        values = {n: to_python(v) for n, v in zip(names, future.result().values, strict=True)}
        values = {k: v for k, v in values.items() if v is not None}
        config = controller_config(values, ignore_unknown=True)
        self.controller_specs, _ = field_specs(config)  # with 'active' if it hosts the backup
        hosted = values.get('backup.enabled') is True
        settings = self.params.config
        if settings.backup and not hosted:
            self.get_logger().error(
                f'backup: true, but {self.client.remote_node_name} has no backup PI '
                '(backup.enabled: false): a failed recovery raises an alarm only'
            )
            settings = replace(settings, backup=False)
        self.supervisor = Supervisor(settings, config)
        self.perf_pub = create_sample_publisher(self, Float64MultiArray, 'supervisor/performance')
        self.decision_pub = create_sample_publisher(self, String, 'supervisor/decision')
        inputs: dict[str, type] = {'setpoint': Float64, 'y': Float64, 'u': Float64}
        # Sample indices from the acks: a restarted controller or scenario stays aligned.
        stamps = {'u': 'controller/done', 'setpoint': 'scenario/done'}
        self.model_topic = '' if hosted else supervisor_model_topic(controller_settings(values))
        if hosted:
            inputs[SUPERVISED_TOPIC] = Float64MultiArray
            stamps[SUPERVISED_TOPIC] = 'controller/done'
        elif self.model_topic:  # the model in use, as the in-process loop tells it
            inputs[self.model_topic] = Float64MultiArray
            if self.model_topic == 'model':
                stamps['model'] = 'estimator/done'
        elif (fixed := controller_settings(values).fixed_model()) is not None:
            self.supervisor.observe_model(*fixed)
        self.inputs = IndexedCollector(
            self, inputs, self._on_sample, stamps=stamps, on_restart=self._on_restart
        )
        self.gate = ReadyGate(
            self,
            self.handshake.counts(),
            {'supervisor/performance': self.perf_pub, 'supervisor/decision': self.decision_pub},
            self._ready,
            unmatched=self.inputs.unmatched_inputs,
        )
        self._unsent_timer = self.create_timer(0.2, self._send_unsent)  # rare: a restart
        self.get_logger().info(f'supervising {self.client.remote_node_name}')

    # -- one sample -------------------------------------------------------------------------
    def _on_sample(self, t: int, values: dict[str, Any]) -> None:
        if not hasattr(self, 'done_pub'):  # not matched yet (a restart): skip the sample
            return
        if self.supervisor is None:  # the subscriptions exist only after it
            return
        report = values.get(SUPERVISED_TOPIC)
        if report is not None:  # the model of this sample's set_model (the return)
            apply_report(self.supervisor, array_parts(report))
        elif self.model_topic:  # the model the controller takes at this sample, if accepted
            A, B, accepted = model_from_parts(array_parts(values[self.model_topic]))
            if accepted:
                self.supervisor.observe_model(A, B)
        if t in self._disturbances:  # the scenario's load change at this sample
            self.supervisor.note_disturbance()
        changes = self.supervisor.observe(values['setpoint'], values['y'], values['u'])
        if self._controller_restarted:
            changes = self._reassert(t, changes or {})
        since = time.monotonic()
        if self._unsent is not None:  # still waiting for the services: this sample's join them
            t_old, old, since = self._unsent
            self._unsent = None
            self._finish(t_old)
            changes = {**old, **(changes or {})}
        if not changes:
            self._finish(t)
            return
        if self.client.services_are_ready():
            self._set(t, changes)
        else:  # a restarted controller's services not matched yet: a request now would be lost
            self._unsent = (t, changes, since)

    def _set(self, t: int, changes: Mapping[str, object]) -> None:
        parameters = self._changes_to_parameters(changes)
        self.client.set_parameters_atomically(
            parameters, callback=lambda f: self._applied(t, changes, f)
        )

    def _send_unsent(self) -> None:
        """Send the changes held back until the controller's parameter services are matched
        (at most :data:`SERVICE_WAIT_S`; then the sample ends without them, reported)."""
        if self._unsent is None:
            return
        t, changes, since = self._unsent
        if self.client.services_are_ready():
            self._unsent = None
            self._set(t, changes)
        elif time.monotonic() - since > SERVICE_WAIT_S:
            self._unsent = None
            msg = (
                f'{t} not applied: no parameter service of {self.client.remote_node_name} '
                f'after {SERVICE_WAIT_S} s: {dict(changes)}'
            )
            self.get_logger().error(msg)
            self.decision_pub.publish(String(data=msg))
            self._finish(t)

    def _on_restart(self, topic: str) -> None:
        if topic in ('u', 'controller/done'):
            self._controller_restarted = True

    def _reassert(self, t: int, changes: Mapping[str, object]) -> dict[str, object]:
        """The settings applied before the controller restarted, with this sample's changes
        (which win)."""
        self._controller_restarted = False
        again = {k: v for k, v in self.imposed.items() if k not in changes}
        if again:
            msg = (
                f'{t} reassert: the controller restarted with its configured parameters; '
                f'setting again what this supervisor had applied {again}'
            )
            self.get_logger().warning(msg)
            self.decision_pub.publish(String(data=msg))
        return {**again, **changes}

    def _changes_to_parameters(self, changes: Mapping[str, object]) -> list[Parameter]:
        values, unknown = parameter_values(self.controller_specs, changes)
        for name in unknown:
            self.get_logger().error(f'change {name}: not a controller parameter')
        return [Parameter(name, value=value) for name, value in values]

    def _applied(self, t: int, changes: Mapping[str, object], future: Future) -> None:
        result = future.result().result
        if result.successful:
            self.imposed.update(changes)
        else:
            msg = f'{t} rejected: the controller refused {dict(changes)}: {result.reason}'
            self.get_logger().error(msg)
            self.decision_pub.publish(String(data=msg))
        self._finish(t)

    def _finish(self, t: int) -> None:
        if self.supervisor is None:
            return
        self.perf_pub.publish(float_array(performance_parts(self.supervisor)))
        decisions = self.supervisor.decisions
        for decision in decisions[self._decisions :]:
            self.decision_pub.publish(String(data=decision_text(decision)))
        self._decisions = len(decisions)
        self.done_pub.publish(UInt64(data=t))


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``supervisor_node``."""
    return run_node(SupervisorNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
