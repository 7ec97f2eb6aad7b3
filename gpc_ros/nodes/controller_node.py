# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Controller node: GPC, pole placement or PID on the incremental control law.

Parameters: ``controller_type`` (``gpc``, ``pp``, ``pid``), ``adaptive``, ``model_A``,
``model_B``, ``model_from_plant``, ``startup.*`` (all read-only,
:class:`gpc_ros.scenario.stack.ControllerSettings`), the controller config fields (``GPCConfig``,
``PPConfig`` or ``PIDConfig``: polynomials as text, ``limits.u_min`` ...; dynamic except
``sample_time_s``), ``manual.u`` (:class:`ManualMode`: the operator's manual mode, a fixed u,
.nan back to automatic, bumplessly), and ``timing.*`` (:class:`ControllerTiming`: ``mode``,
``period_s``, ``deadline_s``, ``late_input``, ``previous_acks``). With ``backup.enabled``
(read-only ``backup.*``) it hosts the operations supervisor's backup PI and the dynamic ``active``
(``adaptive``/``backup``) switches bumplessly (:mod:`gpc_ros.nodes.backup_link`, which also
publishes ``controller/supervised`` with every ack).

Lock step: per sample ``t`` it takes ``y`` (y(t)), ``u_applied`` (u_applied(t-1)),
``setpoint`` (w(t)) and, when adaptive, ``model`` (model(t)) or, with ``model_from_plant``,
``plant/true_model`` (and, with ``timing.previous_acks``, for example ``supervisor/done``, that
ack of sample t-1: a supervisor's retune after u(t-1) then applies from u(t) without the plant
waiting for the supervisor); it publishes ``u`` (u(t)) and the ack ``controller/done`` (data =
t; it stamps ``u`` for the plant), then ``controller/diagnostics``
(:data:`gpc_ros.scenario.layouts.DIAGNOSTICS_LABELS`). The first sample it receives resets the law
at
``(u_applied, y)``, so a restarted controller continues bumplessly from what the actuator holds.

Real time (``timing.mode: realtime``): the controller acts as soon as a sample's inputs are
in. Sample ``t`` is complete when ``y(t)``, ``u_applied(t-1)``, ``setpoint(t)`` and (adaptive)
``model(t)`` have arrived, each matched to ``t`` as in lock step; ``u(t)`` then goes out at once
(with its ack ``controller/done`` = t), so it is computed from the ``y(t)`` of the same sample.
Its own wall-clock timer is the deadline: a sample still incomplete ``timing.deadline_s``
(default half of ``timing.period_s``) after the plant published its ``y`` (the message's source
timestamp) is closed; its late messages are dropped when they come, so there is exactly one
``u`` per sample, and:

* a late ``u_applied`` (the plant's own sample): ``u`` is held, not computed from stale data:
  the held ``u`` is republished with its ack;
* a late ``setpoint`` or ``model`` with ``timing.late_input: latest`` (the default): ``u(t)`` is
  computed from the fresh ``y(t)`` and the latest value of the late input (the setpoint or model
  of an earlier sample); with ``timing.late_input: hold`` (or no value yet) ``u`` is held.

Either way the late inputs are reported on ``/diagnostics`` (WARN ``controller: realtime``, keys
``sample``, ``late``, ``action`` (``held`` or ``latest``), ``u``; a throttled log): the
controller never acts on stale data silently. A late ``y`` is the plant's own lateness: there is
nothing to answer until it comes (then at once, or closed at once if its deadline has passed);
the plant holds u if that is too late for it and reports it; no ``y`` for two periods is
reported once (``action`` ``waiting``: the plant is late or stopped). The deadline check runs
every tenth of a period and is anchored on each ``y``, so a lost tick or a plant that skips a
period under load does not shift it.
"""

from __future__ import annotations

import copy
import math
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

from gpc_ros.core.poly import Poly
from gpc_ros.nodes.backup_link import backup_link
from gpc_ros.nodes.collectors import IndexedCollector
from gpc_ros.nodes.common import import_now, run_node
from gpc_ros.nodes.gates import HandshakeConfig, ReadyGate
from gpc_ros.nodes.lockstep import validate_topics
from gpc_ros.nodes.messages import array_parts, create_sample_publisher, float_array
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.nodes.qos import diagnostics_qos
from gpc_ros.scenario.layouts import diagnostics_parts, model_from_parts
from gpc_ros.scenario.params_files import CONTROLLER_TYPES
from gpc_ros.scenario.plant import node_metadata
from gpc_ros.scenario.stack import ControllerSettings
from gpc_ros.supervision.backup import supervised_controller, supervised_default

LATE_INPUT_POLICIES = ('latest', 'hold')
PLANT_INPUTS = ('y', 'u_applied')
"""Inputs of the plant's own sample: without them ``u`` is held whatever ``late_input`` says."""


@dataclass(frozen=True, slots=True)
class ManualMode:
    """The operator's manual mode (``manual.*`` parameters)."""

    u: float | None = field(
        default=None,
        metadata={
            'doc': 'hold u at this value from the next sample (.nan: automatic, bumplessly: '
            'the law tracks y while in manual)'
        },
    )

    def __post_init__(self) -> None:
        if self.u is not None and not math.isfinite(self.u):
            msg = f'u: must be finite (or .nan: automatic), got {self.u!r}'
            raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class ControllerTiming:
    """How the controller is triggered."""

    mode: str = field(
        default='lockstep',
        metadata={
            'doc': 'lockstep: one u per sample; realtime: u as soon as a sample is complete, '
            'with a wall-clock deadline',
            'read_only': True,
        },
    )
    period_s: float = field(
        default=1.0,
        metadata={'doc': 'realtime: sample period on the wall clock, s', 'read_only': True},
    )
    deadline_s: float = field(
        default=0.0,
        metadata={
            'doc': 'realtime: a sample incomplete this long after the plant published it is '
            'closed (0: half the period)',
            'read_only': True,
        },
    )
    late_input: str = field(
        default='latest',
        metadata={
            'doc': 'realtime, a setpoint or model late at the deadline: latest (use its latest '
            'value, reported) or hold (hold u, reported)'
        },
    )
    previous_acks: tuple[str, ...] = field(
        default=(),
        metadata={
            'doc': "lock step: UInt64 acks of sample t-1 that u(t) waits for ('supervisor/done': "
            'its retune of t-1 applies from u(t), so the plant need not wait for it)',
            'read_only': True,
        },
    )

    def __post_init__(self) -> None:
        if self.mode not in ('lockstep', 'realtime'):
            msg = f"mode: must be 'lockstep' or 'realtime', got {self.mode!r}"
            raise ValueError(msg)
        if not (self.period_s > 0.0 and math.isfinite(self.period_s)):
            msg = f'period_s: must be positive and finite, got {self.period_s!r}'
            raise ValueError(msg)
        if not (0.0 <= self.deadline_s < self.period_s):
            period = self.period_s
            msg = f'deadline_s: must be in [0, period_s = {period!r}), got {self.deadline_s!r}'
            raise ValueError(msg)
        validate_topics('previous_acks', self.previous_acks)
        if self.late_input not in LATE_INPUT_POLICIES:
            msg = (
                f'late_input: must be one of {", ".join(LATE_INPUT_POLICIES)}, '
                f'got {self.late_input!r}'
            )
            raise ValueError(msg)

    def deadline(self) -> float:
        """The deadline after the plant publishes a sample, s."""
        return self.deadline_s or self.period_s / 2.0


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
        self.timing_params = ConfigParameters(self, ControllerTiming(), prefix='timing.')
        self.timing = self.timing_params.config
        ConfigParameters(self, ManualMode(), prefix='manual.')
        self._operator_manual = False
        self.controller = supervised_controller(cls, self.params.config, self.settings.backup)
        self.fixed_model = self.settings.fixed_model()
        self.model: tuple[Poly, Poly] | None = self.fixed_model
        self.started = False
        self.u_pub = create_sample_publisher(self, Float64, 'u')
        self.diag_pub = create_sample_publisher(self, Float64MultiArray, 'controller/diagnostics')
        handshake = ConfigParameters(self, HandshakeConfig(), prefix='handshake.').config
        self.backup = backup_link(self, self.controller, self.settings.backup.enabled)
        publishers = {'u': self.u_pub, **(self.backup.publishers if self.backup else {})}
        self.alarm_pub = self.create_publisher(DiagnosticArray, '/diagnostics', diagnostics_qos())
        inputs: dict[str, type] = {'y': Float64, 'u_applied': Float64, 'setpoint': Float64}
        self.model_topic = ''
        if self.settings.adaptive:
            self.model_topic = 'model'
        elif self.settings.model_from_plant:
            self.model_topic = 'plant/true_model'
        if self.model_topic:
            inputs[self.model_topic] = Float64MultiArray
        self.realtime = self.timing.mode == 'realtime'
        # model and setpoint carry their sample index through the publisher's ack (a restarted
        # estimator or scenario, or a relay in between, stays aligned); y and u_applied come
        # from the plant, which never restarts.
        stamps = {'setpoint': 'scenario/done'}
        if self.model_topic == 'model':
            stamps['model'] = 'estimator/done'
        on_sample = self._on_complete if self.realtime else self._on_sample
        # Real time does not wait for another node's previous sample: u(t) goes out at once.
        previous = () if self.realtime else self.timing.previous_acks
        inputs.update(dict.fromkeys(previous, UInt64))
        self.inputs = IndexedCollector(self, inputs, on_sample, stamps=stamps, previous=previous)
        self.gate = ReadyGate(
            self,
            handshake.counts(),
            publishers,
            self._ready,
            unmatched=self.inputs.unmatched_inputs,
        )
        self.next_sample = -1
        """Real time: the lowest sample not answered yet (-1 before the first y)."""
        self.late_samples = 0
        """Real time: samples closed at their deadline with a late input."""
        self._last_warn = 0.0
        self._silent_since: int | None = None
        """Real time: the first sample of a run without y (reported once)."""
        if self.realtime:
            # The deadline check: a tenth of a period resolution (a late sample is a fault).
            self._timer = self.create_timer(
                self.timing.period_s / 10.0,
                self._on_deadline,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )

    # -- real time: the deadlines --------------------------------------------------------
    def _on_deadline(self) -> None:
        """Close the samples whose deadline has passed: the deadline of sample ``n`` is the
        source timestamp of ``y(n)`` plus ``deadline_s``. A sample is never closed before its
        ``y`` came (a late ``y`` is answered when it comes; the plant holds u if that is too
        late for it), except that the arrival of a newer ``y`` closes every older sample.
        No ``y`` for two periods after the newest is reported once (the plant is late or
        stopped)."""
        newest = self.inputs.newest.get('y', -1)
        if newest < 0:
            return  # no y yet: nothing is due
        if self.next_sample < 0:
            self.next_sample = newest
        age_ns = time.time_ns() - self.inputs.newest_stamp_ns['y']
        last = newest if age_ns >= round(self.timing.deadline() * 1e9) else newest - 1
        while self.next_sample <= last:
            self._close(self.next_sample)
        silent = age_ns >= 2 * round(self.timing.period_s * 1e9)
        if silent and self._silent_since is None and self.next_sample > newest:
            self._silent_since = newest + 1
            msg = f'no y after sample {newest} for two periods: the plant is late or stopped'
            self._report(newest + 1, PLANT_INPUTS, 'waiting', None, msg)

    def _close(self, t: int) -> None:
        """Sample ``t`` is at its deadline and incomplete: hold u or use the latest value of a
        late setpoint or model; report it either way."""
        values, late = self.inputs.take(t)
        self.next_sample = t + 1
        self.late_samples += 1
        if 'y' not in values:  # an older sample whose y never came: nothing to answer
            self._report(t, late, 'missed', None, f'sample {t}: no y; skipped')
            return
        self._y_back(t)
        action = 'held'
        slow = [topic for topic in late if topic not in PLANT_INPUTS]
        if (
            len(slow) == len(late)
            and self.timing_params.config.late_input == 'latest'
            and all(topic in self.inputs.latest for topic in slow)
        ):
            for topic in slow:
                values[topic] = self.inputs.latest[topic]
            action = 'latest'
        if action == 'latest':
            u = self._compute(t, values)
            what = 'u computed with the latest value'
        else:
            u = self.controller.runtime.u if self.started else values.get('u_applied')
            if u is not None and hasattr(self, 'done_pub'):
                # u and its stamp together: the plant pairs the k-th u with the k-th ack
                self.u_pub.publish(Float64(data=u))
                if self.backup:
                    self.backup.publish(t)
                self.done_pub.publish(UInt64(data=t))
            what = f'holding u = {u}'
        self._report(
            t, late, action, u, f'sample {t}: no {", ".join(late)} by the deadline; {what}'
        )

    def _report(self, t: int, late: Sequence[str], action: str, u: float | None, msg: str) -> None:
        now = time.monotonic()
        if now - self._last_warn > 1.0:  # a throttled log; the diagnostics carry every sample
            self._last_warn = now
            self.get_logger().warning(msg)
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN,
            name=f'{self.get_fully_qualified_name()}: realtime',
            message=msg,
            values=[
                KeyValue(key='sample', value=str(t)),
                KeyValue(key='late', value=','.join(late)),
                KeyValue(key='action', value=action),
                KeyValue(key='u', value=repr(u)),
            ],
        )
        self.alarm_pub.publish(DiagnosticArray(status=[status]))

    def _on_complete(self, t: int, values: dict[str, Any]) -> None:
        """Real time: every input of sample ``t`` is in: answer it now."""
        if self.next_sample < 0:
            self.next_sample = t
        while self.next_sample < t:  # older samples left incomplete (a lost tick): close them
            self._close(self.next_sample)
        self.next_sample = t + 1
        self._y_back(t)
        self._compute(t, values)

    def _y_back(self, t: int) -> None:
        if self._silent_since is not None:
            gap = t - self._silent_since
            self._silent_since = None
            self.get_logger().info(f'sample {t}: y is back after {gap} samples without')

    def _ready(self) -> None:
        if self.settings.controller_type in ('gpc', 'pp'):
            import_now('scipy.linalg.lapack')  # the first design's LAPACK, not inside sample 0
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

    def manual_mode(self) -> float | None:
        """The operator's manual u (``manual.u``), None in automatic."""
        value = self.get_parameter('manual.u').value
        return None if value is None or math.isnan(value) else float(value)

    # -- one sample ----------------------------------------------------------------------
    def _on_sample(self, t: int, values: dict[str, Any]) -> None:
        self._compute(t, values)

    def _compute(self, t: int, values: dict[str, Any]) -> float | None:
        """u(t) from the inputs of sample ``t``: publish ``u`` and its ack first (the plant
        and the supervisor wait for them), then the diagnostics."""
        if not hasattr(self, 'done_pub'):  # not matched yet (a restart): skip the sample
            return None
        y, u_applied, w = values['y'], values['u_applied'], values['setpoint']
        if not self.started and math.isfinite(y) and math.isfinite(u_applied):
            # the first sample with a measurement (an outside plant's first samples may be
            # missed, NaN: u is held at its initial value until then)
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
        operator = self.manual_mode()
        if manual is not None:
            self.controller.set_mode('manual', manual)
        elif operator is not None:  # the operator's manual mode (manual.u)
            self.controller.set_mode('manual', operator)
            self._operator_manual = True
        elif self._operator_manual or (t == startup.n_samples and t > 0):
            self._operator_manual = False
            self.controller.set_mode('auto')
        u: float = self.controller.step(w, y, u_applied=u_applied)
        self.u_pub.publish(Float64(data=u))
        if self.backup:
            self.backup.publish(t)
        self.done_pub.publish(UInt64(data=t))
        in_manual = manual is not None or operator is not None
        parts = diagnostics_parts(self.controller, self.model, manual=in_manual)
        self.diag_pub.publish(float_array(parts))
        if dict(parts)['qp_fallback'] == [1.0]:
            self._report_fallback(t, u)
        return u

    def _report_fallback(self, t: int, u: float) -> None:
        """The constrained GPC's QP failed this sample: the clipped unconstrained move went out."""
        detail = str(getattr(self.controller.diagnostics, 'qp_detail', ''))
        msg = (
            f'sample {t}: constrained GPC QP failed ({detail}); clipped unconstrained move u = {u}'
        )
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN,
            name=f'{self.get_fully_qualified_name()}: constrained',
            message=msg,
            values=[
                KeyValue(key='sample', value=str(t)),
                KeyValue(key='detail', value=detail),
                KeyValue(key='u', value=repr(u)),
            ],
        )
        self.alarm_pub.publish(DiagnosticArray(status=[status]))


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``controller_node``."""
    return run_node(ControllerNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
