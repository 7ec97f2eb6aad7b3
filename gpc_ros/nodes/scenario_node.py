# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Scenario node: the setpoint sequence and the timed parameter changes of a run.

Parameters (read-only, :class:`gpc_ros.scenario.stack.ScenarioConfig`): ``duration_s``,
``setpoint_times_s``, ``setpoint_values``, ``events`` (``'TIME_S NODE PARAM VALUE'``, VALUE
read as YAML), ``sample_time_s`` and ``plant_node``: the node that takes the events of target
``plant`` (default the plant node; ``gpc-ros run`` with an outside plant sets it to
``outside_plant``, the outside-sim node, unless the scenario section sets it).

On ``/clock`` = t Ts from the plant it first applies the events due at sample t, one after the
other, through the target node's SetParameters service, waiting for each response (a rejected
event is logged with the node's reason and the run goes on), then publishes ``setpoint``
(w(t)) and the ack ``scenario/done`` (data = t).

Publishing ahead (``publish_ahead``, read-only, 0 or 1, default 1): right after w(t) it also
publishes w(t+1) and its ack when no event is due at t+1 (an event's changes must not reach
its target before sample t+1) and t+1 is a sample of the schedule; /clock of t+1 then finds
it out already. The setpoint is then off the critical path of every sample without an event:
the estimator and controller find w(t) waiting when y(t) comes. The receivers match each
setpoint to its sample by the ack's index, so nothing else changes; one sample at most, so a
run stopped early has at most one setpoint more than ``/clock`` (the bag's alignment rule,
:data:`gpc_ros.bag.io.PER_SAMPLE_SLACK`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64, UInt64

from gpc_ros.core.settings import current_values
from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.gates import HandshakeConfig, ReadyGate
from gpc_ros.nodes.messages import create_sample_publisher
from gpc_ros.nodes.param_tools import to_python
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.nodes.qos import lockstep_qos
from gpc_ros.scenario.handshake import coerce_param_value
from gpc_ros.scenario.stack import ScenarioConfig, build_schedule
from gpc_ros.sim.simulator import Event

WAIT_REPORT_S = 5.0
"""How often the start-up says which event target's parameter services are not up yet."""


class ScenarioNode(Node):
    """Publishes w(t) for every sample after applying the events of t."""

    def __init__(self) -> None:
        super().__init__('scenario')
        self.params = ConfigParameters(self, ScenarioConfig(), on_change=self._retune)
        self.operator = self.params.config.setpoint
        """The operator's setpoint (``setpoint`` parameter or the operator topic), or None."""
        self.schedule = build_schedule(current_values(self.params.config))
        self.setpoints = self.schedule.setpoint_array()
        self.events: dict[int, list[Event]] = {}
        for event in self.schedule.events:
            self.events.setdefault(event.sample, []).append(event)
        self.param_clients: dict[str, AsyncParameterClient] = {}
        self.sample_time_s = self.params.config.sample_time_s
        self.ahead = int(
            self.declare_parameter(
                'publish_ahead',
                1,
                ParameterDescriptor(
                    description='publish w(t+1) right after w(t) when no event is due at t+1 '
                    '(0: only on /clock of t+1)',
                    read_only=True,
                    integer_range=[IntegerRange(from_value=0, to_value=1, step=1)],
                ),
            ).value
        )
        self.published = -1
        """The highest sample whose setpoint is out."""
        topic = self.declare_parameter(
            'setpoint_topic',
            'setpoint',
            ParameterDescriptor(description='the per-sample setpoint w(t)', read_only=True),
        ).value
        self.setpoint_pub = create_sample_publisher(self, Float64, topic)
        operator = self.declare_parameter(
            'operator_topic',
            '',
            ParameterDescriptor(
                description="Float64 topic any node may publish the operator's setpoint on "
                "('' off)",
                read_only=True,
            ),
        ).value
        if operator:
            self.create_subscription(Float64, operator, self._on_operator, 10)
        self.plant_node = self.params.config.plant_node or 'plant'
        """The node that takes the events of target ``plant``."""
        self.applied: list[tuple[int, str, str, bool, str]] = []
        for event in self.schedule.events:
            self._client(event.target)
        # The ack publisher is the plant's sign that the scenario is ready: it is created once
        # every event target's parameter services are up (a request sent earlier may be lost).
        self.handshake = ConfigParameters(self, HandshakeConfig(), prefix='handshake.').config
        # Read /clock from the start: the gate waits until this reader has matched the plant's
        # writer (see ReadyGate), so /clock of the first sample after our ack exists reaches us.
        self.clock_sub = self.create_subscription(
            ClockMsg, '/clock', self._on_clock, lockstep_qos()
        )
        self._created_s = time.monotonic()
        self._wait_reported_s = 0.0
        self._ready_timer = self.create_timer(0.05, self._when_ready)

    def _when_ready(self) -> None:
        waiting = [
            self.plant_node if t == 'plant' else t
            for t, c in self.param_clients.items()
            if not c.services_are_ready()
        ]
        if waiting:
            waited = time.monotonic() - self._created_s
            if waited - self._wait_reported_s >= WAIT_REPORT_S:
                self._wait_reported_s = waited
                self.get_logger().warning(
                    f'waiting {waited:.0f} s for the parameter services of '
                    f'{", ".join("/" + n for n in waiting)} (the target of events)'
                )
            return
        self._ready_timer.cancel()
        self.gate = ReadyGate(
            self,
            self.handshake.counts(),
            {'setpoint': self.setpoint_pub},
            self._ready,
            unmatched=lambda: [] if self.clock_sub.get_publisher_count() else ['/clock'],
        )

    def _ready(self) -> None:
        self.done_pub = create_sample_publisher(self, UInt64, 'scenario/done')

    def _client(self, target: str) -> AsyncParameterClient:
        """The parameter client of an event's target node (``plant``: ``plant_node``)."""
        if target not in self.param_clients:
            ns = self.get_namespace().rstrip('/')
            node = self.plant_node if target == 'plant' else target
            self.param_clients[target] = AsyncParameterClient(self, f'{ns}/{node}')
        return self.param_clients[target]

    def _on_clock(self, msg: ClockMsg) -> None:
        if not hasattr(self, 'done_pub'):  # not ready yet (a restart mid-run): skip it
            return
        ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        t = round(ns * 1e-9 / self.sample_time_s)
        if t <= self.published:  # published ahead: nothing is due at t
            self._ahead(t)
            return
        self._apply(t, list(self.events.get(t, ())))

    def _retune(self, config: ScenarioConfig) -> None:
        if config.setpoint != self.operator:
            self.get_logger().info(f'operator setpoint {config.setpoint} from the next sample')
        self.operator = config.setpoint

    def _on_operator(self, msg: Float64) -> None:
        """The operator topic sets the ``setpoint`` parameter (recorded on
        ``/parameter_events`` like any change)."""
        result = self.set_parameters([Parameter('setpoint', value=float(msg.data))])[0]
        if not result.successful:
            self.get_logger().warning(f'operator setpoint {msg.data!r} rejected: {result.reason}')

    def _publish(self, t: int) -> None:
        w = self.operator
        if w is None:
            w = float(self.setpoints[min(t, self.setpoints.size - 1)])
        self.setpoint_pub.publish(Float64(data=w))
        self.done_pub.publish(UInt64(data=t))
        self.published = t

    def _ahead(self, t: int) -> None:
        """w(t+1) now, if allowed (see the module docstring)."""
        nxt = t + 1
        # samples 0 .. n_samples - 1: nothing ahead of the last one (the plant ends after it)
        allowed = self.ahead and nxt < self.schedule.n_samples and nxt not in self.events
        if allowed and nxt > self.published:
            self._publish(nxt)

    def _apply(self, t: int, pending: list[Event]) -> None:
        if not pending:
            self._publish(t)
            self._ahead(t)
            return
        event, rest = pending[0], pending[1:]
        client = self._client(event.target)
        names = list(event.changes)

        def got(future: Future) -> None:
            current = [to_python(v) for v in future.result().values]
            if len(current) != len(names):  # the service answers nothing for an unknown name
                node = self.plant_node if event.target == 'plant' else event.target
                reason = f'/{node} has no parameter {", ".join(names)}'
                self.get_logger().error(f'sample {t}: {event.target} {dict(event.changes)} '
                                        f'rejected: {reason}')  # fmt: skip
                self.applied.append((t, event.target, names[0], False, reason))
                self._apply(t, rest)
                return
            parameters = [
                Parameter(name, value=coerce_param_value(value, event.changes[name]))
                for name, value in zip(names, current, strict=True)
            ]
            client.set_parameters_atomically(parameters, callback=done)

        def done(future: Future) -> None:
            result = future.result().result
            text = f'{event.target} {dict(event.changes)}'
            if result.successful:
                self.get_logger().info(f'sample {t}: set {text}')
            else:
                self.get_logger().error(f'sample {t}: {text} rejected: {result.reason}')
            self.applied.append((t, event.target, names[0], result.successful, result.reason))
            self._apply(t, rest)

        client.get_parameters(names, callback=got)


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``scenario_node``."""
    return run_node(ScenarioNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
