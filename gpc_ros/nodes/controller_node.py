# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Controller node: GPC, pole placement or PID on the incremental control law.

Parameters: ``controller_type`` (``gpc``, ``pp``, ``pid``), ``adaptive``, ``model_A``,
``model_B``, ``model_from_plant``, ``startup.*`` (all read-only,
:class:`gpc_ros.stack.ControllerSettings`), the controller config fields (``GPCConfig``,
``PPConfig`` or ``PIDConfig``: polynomials as text, ``limits.u_min`` ...; dynamic except
``sample_time_s``), and ``timing.mode`` (``lockstep`` or ``realtime``), ``timing.period_s``.
With ``backup.enabled`` (read-only ``backup.*``) it hosts the operations supervisor's backup PI
and the dynamic ``active`` (``adaptive``/``backup``) switches bumplessly
(:mod:`gpc_ros.nodes.backup_link`, which also publishes ``controller/supervised``).

Lock step: per sample ``t`` it takes ``y`` (y(t)), ``u_applied`` (u_applied(t-1)),
``setpoint`` (w(t)) and, when adaptive, ``model`` (model(t)) or, with ``model_from_plant``,
``plant/true_model``; it publishes ``u`` (u(t)), ``controller/diagnostics``
(:data:`gpc_ros.stack.DIAGNOSTICS_LABELS`) and the ack ``controller/done`` (data = t; it stamps
``u`` for the plant). The first sample it receives resets the law at ``(u_applied, y)``, so a
restarted controller continues bumplessly from what the actuator holds.

Real time: a wall-clock timer of ``timing.period_s``, ticking half a period after the plant
publishes (phase from the first ``y``); from the first complete set of inputs on, each tick uses
the newest value of every input; if an input has no new message since the last tick the output
is held (not computed from stale data: the held u is republished with its ack) and the late
input is reported on ``/diagnostics`` (WARN, keys ``tick``, ``late``, ``held_u``; a throttled
log).
"""

from __future__ import annotations

import copy
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import (  # type: ignore[import-untyped]
    DiagnosticArray,
    DiagnosticStatus,
    KeyValue,
)
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray, UInt64

from gpc_ros.backup import supervised_controller, supervised_default
from gpc_ros.nodes.backup_link import backup_link
from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.lockstep import (
    HandshakeConfig,
    IndexedCollector,
    ReadyGate,
    array_parts,
    create_sample_publisher,
    diagnostics_qos,
    float_array,
    lockstep_qos,
    subscribe_with_info,
)
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.poly import Poly
from gpc_ros.stack import (
    CONTROLLER_TYPES,
    DIAGNOSTICS_LABELS,
    ControllerSettings,
    controller_diagnostics,
    model_from_parts,
    node_metadata,
)


@dataclass(frozen=True, slots=True)
class ControllerTiming:
    """How the controller is triggered."""

    mode: str = field(
        default='lockstep',
        metadata={'doc': 'lockstep: one u per sample; realtime: own timer', 'read_only': True},
    )
    period_s: float = field(
        default=1.0, metadata={'doc': 'realtime: timer period, s', 'read_only': True}
    )

    def __post_init__(self) -> None:
        if self.mode not in ('lockstep', 'realtime'):
            msg = f"mode: must be 'lockstep' or 'realtime', got {self.mode!r}"
            raise ValueError(msg)
        if not self.period_s > 0.0:
            msg = f'period_s: must be positive, got {self.period_s!r}'
            raise ValueError(msg)


class ControllerNode(Node):
    """Answers every sample with one control value."""

    def __init__(self) -> None:
        super().__init__('controller')
        self.settings: ControllerSettings = ConfigParameters(self, ControllerSettings()).config
        default, cls = CONTROLLER_TYPES[self.settings.controller_type]
        default = supervised_default(default, self.settings.backup)  # + active (backup PI)
        self.params = ConfigParameters(
            self,
            default,
            metadata=node_metadata('controller', default),
            on_change=self._retune,
            validate=self._trial_retune,
        )
        self.timing = ConfigParameters(self, ControllerTiming(), prefix='timing.').config
        self.controller = supervised_controller(cls, self.params.config, self.settings.backup)
        self.fixed_model = self.settings.fixed_model()
        self.model: tuple[Poly, Poly] | None = self.fixed_model
        self.started = False
        self.u_pub = create_sample_publisher(self, Float64, 'u')
        self.diag_pub = create_sample_publisher(self, Float64MultiArray, 'controller/diagnostics')
        handshake = ConfigParameters(self, HandshakeConfig(), prefix='handshake.').config
        self.backup = backup_link(self, self.controller, self.settings.backup.enabled)
        publishers = {'u': self.u_pub, **(self.backup.publishers if self.backup else {})}
        self.gate = ReadyGate(self, handshake.counts(), publishers, self._ready)
        self.alarm_pub = self.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())
        inputs: dict[str, type] = {'y': Float64, 'u_applied': Float64, 'setpoint': Float64}
        self.model_topic = ''
        if self.settings.adaptive:
            self.model_topic = 'model'
        elif self.settings.model_from_plant:
            self.model_topic = 'plant/true_model'
        if self.model_topic:
            inputs[self.model_topic] = Float64MultiArray
        realtime = self.timing.mode == 'realtime'
        # model and setpoint carry their sample index through the publisher's ack (a restarted
        # estimator or scenario, or a relay in between, stays aligned); y and u_applied come
        # from the plant, which never restarts.
        stamps = {'setpoint': 'scenario/done'}
        if self.model_topic == 'model':
            stamps['model'] = 'estimator/done'
        self.inputs = IndexedCollector(
            self, inputs, None if realtime else self._on_sample, stamps=stamps
        )
        self.tick = 0
        self._seen: dict[str, int] = {}
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer: Any = None
        self._last_warn = 0.0
        if realtime:
            subscribe_with_info(self, Float64, 'y', self._set_phase, lockstep_qos(1))

    def _set_phase(self, msg: Float64, info: Any) -> None:
        """Real time: the first ``y`` sets the phase of the timer: it ticks half a period after
        the plant publishes (from the message's source timestamp, so a slow first delivery does
        not shift it), and plant and controller never tick at the same moment (a tick would then
        see zero or two new samples by chance)."""
        if self._timer is not None:
            return
        period_ns = round(self.timing.period_s * 1e9)
        age_ns = time.time_ns() - int(info['source_timestamp'])
        wait_ns = max((period_ns // 2 - age_ns) % period_ns, 1_000_000)
        self._timer = self.create_timer(wait_ns * 1e-9, self._start_ticks, clock=self._steady)

    def _start_ticks(self) -> None:
        self.destroy_timer(self._timer)
        self._timer = self.create_timer(self.timing.period_s, self._on_tick, clock=self._steady)
        self._on_tick()

    def _ready(self) -> None:
        self.done_pub = create_sample_publisher(self, UInt64, 'controller/done')

    def _retune(self, config: Any) -> None:
        self.controller.retune(config)

    def _trial_retune(self, config: Any) -> None:
        """Reject a tuning the controller cannot take: retune a copy first (a valid config
        can still fail to give a law, for example a PID gain of 1e308 or a GPC design that is
        singular on the current model), so the real retune after the set cannot raise."""
        controller = getattr(self, 'controller', None)
        if controller is None:  # start-up: the constructor builds it from this config
            return
        trial = copy.deepcopy(controller)
        try:
            trial.retune(config)
        except (ValueError, ArithmeticError) as exc:
            msg = f'the controller cannot use this tuning: {exc}'
            raise ValueError(msg) from None

    def _on_sample(self, t: int, values: dict[str, Any]) -> None:
        if not hasattr(self, 'done_pub'):  # not matched yet (a restart): skip the sample
            return
        y, u_applied, w = values['y'], values['u_applied'], values['setpoint']
        if not self.started:
            self.started = True
            self.controller.reset(u_applied, y)  # bumpless (re)start from the actuator
            self.get_logger().info(f'first sample {t}: starting from u = {u_applied}, y = {y}')
        if self.model_topic:
            A, B, accepted = model_from_parts(array_parts(values[self.model_topic]))
            if accepted:
                self.model = (A, B)
                self.controller.set_model(A, B)
        elif self.fixed_model is not None:
            self.controller.set_model(*self.fixed_model)
        startup = self.settings.startup
        manual = startup.manual_output(t)
        if manual is not None:
            self.controller.set_mode('manual', manual)
        elif t == startup.n_samples and t > 0:
            self.controller.set_mode('auto')
        u = self.controller.step(w, y, u_applied=u_applied)
        self.u_pub.publish(Float64(data=u))
        diag = controller_diagnostics(self.controller, self.model, manual=manual is not None)
        parts = [(k, [v]) for k, v in zip(DIAGNOSTICS_LABELS, diag, strict=True)]
        self.diag_pub.publish(float_array(parts))
        if self.backup:
            self.backup.publish(t)
        self.done_pub.publish(UInt64(data=t))

    def _on_tick(self) -> None:
        arrivals = dict(self.inputs.arrivals)
        late = [
            topic
            for topic in self.inputs.topics
            if arrivals.get(topic, 0) <= self._seen.get(topic, 0)
        ]
        self._seen = arrivals
        self.inputs.take(self.inputs.next_sample + 10**9)  # latest-value semantics: no queue
        t, self.tick = self.tick, self.tick + 1
        if late and not self.started:  # waiting for the first complete inputs: nothing to hold
            return
        if late:
            u = self.controller.runtime.u
            msg = f'tick {t}: no new {", ".join(late)}; holding u = {u}'
            now = time.monotonic()
            if now - self._last_warn > 1.0:  # a throttled log; the diagnostics carry every tick
                self._last_warn = now
                self.get_logger().warning(msg)
            status = DiagnosticStatus(
                level=DiagnosticStatus.WARN,
                name=f'{self.get_fully_qualified_name()}: realtime',
                message=msg,
                values=[
                    KeyValue(key='tick', value=str(t)),
                    KeyValue(key='late', value=','.join(late)),
                    KeyValue(key='held_u', value=repr(u)),
                ],
            )
            self.alarm_pub.publish(DiagnosticArray(status=[status]))
            if self.started and hasattr(self, 'done_pub'):
                # u and its stamp together: the plant pairs the k-th u with the k-th ack
                self.u_pub.publish(Float64(data=u))
                if self.backup:
                    self.backup.publish(t)
                self.done_pub.publish(UInt64(data=t))
            return
        self._on_sample(t, dict(self.inputs.latest))


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``controller_node``."""
    return run_node(ControllerNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
