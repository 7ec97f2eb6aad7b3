# mypy: disable-error-code="no-untyped-call"
# (rclpy ships py.typed but leaves many functions unannotated.)
"""Plant node: the process simulator, owner of time (``/clock``) and driver of the lock step.

Parameters: ``plant`` (read-only: ``A`` .. ``F``, ``C_time_varying``, ``stirred_tank``,
``tanks``), the plant's config fields (those with a setter on the plant, such as
``inlet_flow_cm3_s`` or ``input_disturbance``, are dynamic; the rest read-only), and
``lockstep.*`` (:class:`gpc_ros.nodes.lockstep.LockstepConfig`).

Per sample ``t`` it publishes ``/clock`` = t Ts, ``y`` (y(t)), ``u_applied`` (u applied over
the last sample, u_applied(t-1)), ``plant/signals`` (Float64MultiArray, one dimension per
signal name), ``plant/true_model`` (linear plants: the exact model of the step from t, the
``model`` layout) and ``plant/d_u``, ``plant/d_y`` (linear plants), then waits for ``u(t)``
(stamped by ``controller/done``) and the acks before stepping. A missing ``u`` is held and
reported on ``/diagnostics``.

A restart (``restart.journal``, :class:`PlantRestart`): the node appends what the plant is given
(each step's u, each settings change, each sample before it is published) to a journal
(:class:`gpc_ros.scenario.plant.PlantJournal`). Started with an existing journal, it replays it, so
the
simulated process continues from the exact state it had, and resumes with the first sample it had
not begun to publish (if that one was out, its u went to the dead node and is lost: the actuator
holds the last u over it, as a real one would, and the plant goes on with the next). Each node
incarnation publishes ``plant/sample`` (UInt64, data = its first sample t0; transient local) once,
before its first outputs, from which the other nodes learn the sample index of a restarted
plant's messages (DDS sequence numbers begin again at 1; a node that joins later gets it too). The
resume and the held sample are reported on ``/diagnostics`` (WARN ``plant: restart``, keys
``sample``, ``replayed``, ``held_u``). In lock step the simulated time stands still while the node
is down.

Measurement faults and screening (thesis 10.1.2.1): ``fault.*``
(:class:`gpc_ros.supervision.screen.SensorFault`) and ``screen.*``
(:class:`gpc_ros.supervision.screen.ScreenConfig`),
applied by the plant's :class:`gpc_ros.supervision.screen.MeasurementChain` exactly as in-process.
A
scenario event sets a fault, for example ``'80.0 plant fault.samples 3'`` then
``'80.0 plant fault.mode nan'``. A rejected reading is published on ``y`` as NaN; each
corrupted or rejected reading is reported on ``/diagnostics`` (WARN ``plant: measurement``,
keys ``sample``, ``y_raw``, ``reason``, ``rejected``, ``fault``). With the screen on,
``plant/signals`` has the columns ``y_raw``, ``y_rejected`` and ``fault``. The final
statistics count ``measurements_rejected`` and ``faults_injected``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus  # type: ignore[import-untyped]
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray, UInt64

from gpc_ros.core.settings import current_values
from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.lockstep import LockstepConfig, LockstepPlantDriver
from gpc_ros.nodes.messages import create_sample_publisher, float_array
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.nodes.plant_params import declare_plant
from gpc_ros.nodes.qos import PLANT_SAMPLE_TOPIC, plant_sample_qos
from gpc_ros.scenario.layouts import true_model_parts
from gpc_ros.scenario.plant import PlantJournal, make_live_plant
from gpc_ros.supervision.screen import MeasurementConfig, ScreenConfig, SensorFault


@dataclass(frozen=True, slots=True)
class PlantRestart:
    """How a restarted plant node continues (``restart.*`` parameters)."""

    journal: str = field(
        default='',
        metadata={
            'doc': "journal file: replayed at start if it exists, appended to ('' off)",
            'read_only': True,
        },
    )


class ResumingDriver(LockstepPlantDriver):
    """The lock-step driver, starting at ``first_sample`` instead of 0 (a resumed plant), and
    journaling each sample before any of its messages goes out (``/clock`` first): a node
    killed while publishing sample t resumes after t, so no sample is published twice."""

    first_sample = 0
    journal: PlantJournal | None = None

    def _publish(self, t: int) -> None:
        t = t if self.sample >= 0 else self.first_sample
        if self.journal is not None:
            self.journal.published(t)
        super()._publish(t)


class PlantNode(Node):
    """The plant of the stack behind the lock-step driver."""

    def __init__(self) -> None:
        super().__init__('plant')
        name, self.params = declare_plant(self, self._retune)
        self.fault_params = ConfigParameters(
            self, SensorFault(), prefix='fault.', on_change=self._set_fault
        )
        self.screen_params = ConfigParameters(
            self,
            ScreenConfig(),
            prefix='screen.',
            on_change=self._retune_screen,
        )
        measurement = MeasurementConfig(
            fault=self.fault_params.config, screen=self.screen_params.config
        )
        self.plant = make_live_plant(name, self.params.config, measurement)
        self.lockstep = ConfigParameters(
            self,
            LockstepConfig(
                sample_time_s=self.plant.sample_time_s,
                input_stamps=('u:controller/done',),
                ack_topics=('scenario/done',),
            ),
            prefix='lockstep.',
        )
        self._last_warn = 0.0
        self._replaying = False
        self._held_sample: int | None = None
        restart = ConfigParameters(self, PlantRestart(), prefix='restart.').config
        self.journal = PlantJournal(restart.journal) if restart.journal else None
        first, held_u, replayed = self._resume()
        self.y_pub = create_sample_publisher(self, Float64, 'y')
        self.u_pub = create_sample_publisher(self, Float64, 'u_applied')
        self.signals_pub = create_sample_publisher(self, Float64MultiArray, 'plant/signals')
        self.model_pub = (
            create_sample_publisher(self, Float64MultiArray, 'plant/true_model')
            if self.plant.has_true_model
            else None
        )
        self.disturbance_pubs = (
            {
                'd_u': create_sample_publisher(self, Float64, 'plant/d_u'),
                'd_y': create_sample_publisher(self, Float64, 'plant/d_y'),
            }
            if 'input_disturbance' in self.plant.live
            else {}
        )
        # once, with this node's first sample: the index base of its writers (restarts)
        self.sample_pub = self.create_publisher(UInt64, PLANT_SAMPLE_TOPIC, plant_sample_qos())
        self.sample_sent = False
        self.driver = ResumingDriver(
            self,
            self.lockstep.config,
            publish_outputs=self._publish,
            apply_inputs=self._apply,
            initial_inputs={'u': held_u},
        )
        self.driver.first_sample = first
        self.driver.journal = self.journal
        if replayed:
            self._report_resume(first, held_u, replayed)
        self.driver.publishers.update({'y': self.y_pub, 'u_applied': self.u_pub})
        if self.model_pub is not None:
            self.driver.publishers['plant/true_model'] = self.model_pub

    def _resume(self) -> tuple[int, float, int]:
        """Replay the journal: ``(first sample to publish, u held, steps replayed)``."""
        if self.journal is None:
            self.sample = self.plant.reset()
            return 0, self.sample.u_applied, 0
        resume = self.journal.resume(self.plant)
        self.sample = resume.sample
        self._held_sample = resume.held_sample
        if resume.replayed:
            self._sync_parameters()
        return resume.first_sample, resume.u_held, resume.replayed

    def _sync_parameters(self) -> None:
        """The node's parameters take the replayed settings (``param get`` tells the truth)."""
        values = {
            **current_values(self.plant.config),
            **current_values(self.plant.measurement),
        }
        changed = [
            Parameter(name, value=value)
            for name, value in values.items()
            if self.has_parameter(name) and self.get_parameter(name).value != value
        ]
        if changed:
            self._replaying = True
            try:
                self.set_parameters(changed)
            finally:
                self._replaying = False

    def _report_resume(self, first: int, held_u: float, replayed: int) -> None:
        held = self._held_sample
        path = self.journal.path if self.journal else ''
        msg = f'restarted: replayed {replayed} samples of {path}, resuming at sample {first}'
        if held is not None:
            msg += f'; sample {held} held u = {held_u!r} (its u was lost)'
        values = {'sample': str(first), 'replayed': str(replayed), 'held_u': repr(held_u)}
        if held is not None:
            values['held_sample'] = str(held)
        self.driver.report(DiagnosticStatus.WARN, msg, values, name='restart')
        self.get_logger().warning(msg)

    def _journal_change(self, values: Mapping[str, Any]) -> None:
        if self.journal is not None and not self._replaying:
            self.journal.changed(values)

    def _retune(self, config: Any) -> None:
        self.plant.retune(config)
        self._journal_change(current_values(config))

    def _set_fault(self, config: SensorFault) -> None:
        self.plant.chain.set_fault(config)
        self._journal_change(current_values(MeasurementConfig(fault=config)))

    def _retune_screen(self, config: ScreenConfig) -> None:
        self.plant.chain.retune_screen(config)
        values = current_values(MeasurementConfig(screen=config))
        self._journal_change({k: v for k, v in values.items() if k.startswith('screen.')})

    def _report_measurement(self, t: int) -> None:
        """Each corrupted or rejected reading goes to ``/diagnostics``."""
        m = self.plant.last
        chain = self.plant.chain
        self.driver.extra_stats.update(
            faults_injected=str(chain.injected), measurements_rejected=str(chain.rejected)
        )
        if m is None or not m.event:
            return
        what = f'sample {t}: reading {m.raw!r}' + (' (injected fault)' if m.faulty else '')
        msg = f'{what}: rejected, {m.reason}; y published as NaN' if not m.ok else what
        self.driver.report(
            DiagnosticStatus.WARN,
            msg,
            {
                'sample': str(t),
                'y_raw': repr(m.raw),
                'reason': m.reason,
                'rejected': str(not m.ok),
                'fault': m.fault_mode,
            },
            name='measurement',
        )
        now = time.monotonic()
        if now - self._last_warn > 1.0:  # a throttled log; the diagnostics carry each one
            self._last_warn = now
            self.get_logger().warning(msg)

    def _publish(self, t: int) -> None:
        sample = self.sample  # measured: the fault applied, NaN if the screen rejected it
        self._report_measurement(t)
        if not self.sample_sent:
            self.sample_pub.publish(UInt64(data=t))
            self.sample_sent = True
        self.y_pub.publish(Float64(data=sample.y))
        self.u_pub.publish(Float64(data=sample.u_applied))
        self.signals_pub.publish(float_array([(k, [v]) for k, v in sample.signals.items()]))
        if self.model_pub is not None:
            self.model_pub.publish(float_array(true_model_parts(*self.plant.true_model(t))))
        for key, pub in self.disturbance_pubs.items():
            pub.publish(Float64(data=float(sample.signals.get(key, 0.0))))

    def _apply(self, t: int, inputs: Mapping[str, float]) -> None:
        self.sample = self.plant.step(inputs['u'])
        if self.journal is not None:
            self.journal.stepped(inputs['u'])


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``plant_node``: ``plant_node --ros-args --params-file params/x.yaml``."""
    return run_node(PlantNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
