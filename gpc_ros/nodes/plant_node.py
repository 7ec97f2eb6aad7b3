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

Measurement faults and screening (thesis 10.1.2.1, "detecting and eliminating erroneous
measurements"): the plant node is where the measurement enters the loop, so it owns both.

* ``fault.*`` (:class:`SensorFault`) corrupts the reading from the next sample on, for
  ``fault.samples`` samples (0: until ``fault.mode`` is set back to ``none``): ``nan``, ``inf``
  (the sign of ``fault.value``), ``value`` (the reading is ``fault.value``: an out-of-range
  thermocouple), ``offset`` (reading + ``fault.value``: a spike) or ``frozen`` (the reading
  stays at the last one, bit for bit). Set it with a scenario event, for example
  ``'80.0 plant fault.samples 3'`` then ``'80.0 plant fault.mode nan'`` (value and duration
  first: setting ``fault.mode`` starts the fault).
* ``screen.*`` (:class:`ScreenConfig`, off unless ``screen.enabled``) checks every reading:
  non-finite, outside ``(screen.y_min, screen.y_max)`` (a thermocouple clipped at the end of its
  span reads exactly the end, which is out of range), frozen for ``screen.frozen_samples``
  samples, or a jump above ``screen.max_rate`` (the velocity limit of
  :class:`gpc_ros.supervisor.MeasurementScreen`). A rejected reading is published on ``y`` as
  NaN, so the controller holds its output and the estimator holds and pauses learning, and
  reported on ``/diagnostics`` (WARN ``plant: measurement``, keys ``sample``, ``y_raw``,
  ``reason``). With the screen on, ``plant/signals`` has three more columns: ``y_raw`` (the
  reading, fault included), ``y_rejected`` (1.0 when rejected) and ``fault`` (1.0 while a fault
  is injected). The final statistics count ``measurements_rejected`` and ``faults_injected``.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticStatus  # type: ignore[import-untyped]
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray

from gpc_ros.nodes.common import run_node
from gpc_ros.nodes.lockstep import (
    LockstepConfig,
    LockstepPlantDriver,
    create_sample_publisher,
    float_array,
)
from gpc_ros.nodes.params import ConfigParameters
from gpc_ros.stack import (
    PLANT_NAMES,
    default_plant,
    live_fields,
    make_live_plant,
    node_metadata,
    true_model_parts,
)
from gpc_ros.supervisor import MeasurementScreen

FAULT_MODES = ('none', 'nan', 'inf', 'value', 'offset', 'frozen')


@dataclass(frozen=True, slots=True)
class SensorFault:
    """An injected measurement fault (``fault.*`` parameters of the plant node)."""

    mode: str = field(
        default='none',
        metadata={
            'doc': 'none, nan, inf, value (reading = value), offset (reading + value) or '
            'frozen; setting it starts the fault from the next sample'
        },
    )
    value: float = field(default=0.0, metadata={'doc': 'the value of value/offset/inf (sign)'})
    samples: int = field(
        default=1,
        metadata={'doc': 'samples the fault lasts (0: until mode is none)', 'range': (0, 10**9)},
    )

    def __post_init__(self) -> None:
        if self.mode not in FAULT_MODES:
            msg = f'fault.mode: must be one of {", ".join(FAULT_MODES)}, got {self.mode!r}'
            raise ValueError(msg)
        if not math.isfinite(self.value):
            msg = f'fault.value: must be finite (use mode nan or inf), got {self.value!r}'
            raise ValueError(msg)
        if self.samples < 0:
            msg = f'fault.samples: must be >= 0, got {self.samples!r}'
            raise ValueError(msg)


class SensorFaultInjector:
    """Apply a :class:`SensorFault` to the readings, one call of :meth:`apply` per sample."""

    def __init__(self, fault: SensorFault | None = None) -> None:
        self.injected = 0
        """Readings corrupted so far."""
        self._last = math.nan
        self.set(fault or SensorFault())

    def set(self, fault: SensorFault) -> None:
        """Start ``fault`` with the next reading (``mode='none'`` ends any fault)."""
        self.fault = fault
        self._left = fault.samples
        self._frozen: float | None = None

    @property
    def active(self) -> bool:
        """True while the next reading will be corrupted."""
        return self.fault.mode != 'none' and (self.fault.samples == 0 or self._left > 0)

    def apply(self, y: float) -> tuple[float, bool]:
        """The reading with the fault applied and whether a fault was applied."""
        if not self.active:
            self._last = y
            return y, False
        self._left -= 1
        self.injected += 1
        fault = self.fault
        if fault.mode == 'nan':
            value = math.nan
        elif fault.mode == 'inf':
            value = -math.inf if fault.value < 0 else math.inf
        elif fault.mode == 'value':
            value = fault.value
        elif fault.mode == 'offset':
            value = y + fault.value
        else:  # frozen: the last reading before the fault, bit for bit
            if self._frozen is None:
                self._frozen = self._last if math.isfinite(self._last) else y
            value = self._frozen
        return value, True


@dataclass(frozen=True, slots=True)
class ScreenConfig:
    """Measurement screening of the plant node (``screen.*`` parameters)."""

    enabled: bool = field(
        default=False,
        metadata={
            'doc': 'screen every reading; rejected ones are published as NaN',
            'read_only': True,
        },
    )
    max_rate: float | None = field(
        default=None, metadata={'doc': 'velocity limit: largest |y(t) - y_good| per sample'}
    )
    outlier_max_consecutive: int = field(
        default=3,
        metadata={
            'doc': 'a jump repeated this many samples is accepted as real',
            'range': (1, 1000),
        },
    )
    frozen_samples: int = field(
        default=0,
        metadata={'doc': 'a reading unchanged this many samples is frozen (0: off)'},
    )
    y_min: float | None = field(
        default=None, metadata={'doc': 'readings must be above this (sensor span)'}
    )
    y_max: float | None = field(
        default=None, metadata={'doc': 'readings must be below this (sensor span)'}
    )

    def __post_init__(self) -> None:
        if self.max_rate is not None and not (
            math.isfinite(self.max_rate) and self.max_rate > 0.0
        ):
            msg = (
                f'screen.max_rate: must be positive and finite (.nan: off), got {self.max_rate!r}'
            )
            raise ValueError(msg)
        if self.outlier_max_consecutive < 1:
            value = self.outlier_max_consecutive
            msg = f'screen.outlier_max_consecutive: must be >= 1, got {value!r}'
            raise ValueError(msg)
        if self.frozen_samples < 0 or self.frozen_samples == 1:
            msg = f'screen.frozen_samples: must be 0 (off) or >= 2, got {self.frozen_samples!r}'
            raise ValueError(msg)
        for name in ('y_min', 'y_max'):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                msg = f'screen.{name}: must be finite (.nan: off), got {value!r}'
                raise ValueError(msg)
        if self.y_min is not None and self.y_max is not None and not self.y_min < self.y_max:
            msg = f'screen.y_min: must be below y_max = {self.y_max!r}, got {self.y_min!r}'
            raise ValueError(msg)


class MeasurementGuard:
    """The plant node's screen: a span check plus :class:`gpc_ros.supervisor.MeasurementScreen`
    (non-finite, frozen, velocity limit). Implements the ``Screen`` protocol of
    :class:`gpc_ros.supervisor.ScreenedPlant`, so the same checks run in-process."""

    def __init__(self, config: ScreenConfig) -> None:
        self.config = config
        self.screen = MeasurementScreen(
            max_rate=config.max_rate,
            outlier_max_consecutive=config.outlier_max_consecutive,
            frozen_samples=config.frozen_samples or None,
        )
        self.rejected = 0

    def retune(self, config: ScreenConfig) -> None:
        """New thresholds from the next reading; the screen's history is kept."""
        self.config = config
        self.screen.max_rate = config.max_rate
        self.screen.outlier_max_consecutive = config.outlier_max_consecutive
        self.screen.frozen_samples = config.frozen_samples or None

    def check_measurement(self, y: float) -> tuple[bool, str]:
        """``(ok, reason)`` for the reading ``y``."""
        cfg = self.config
        if math.isfinite(y):
            low = cfg.y_min is not None and not y > cfg.y_min
            high = cfg.y_max is not None and not y < cfg.y_max
            if low or high:
                self.rejected += 1
                return False, f'out of range: {y!r} not inside ({cfg.y_min!r}, {cfg.y_max!r})'
        ok, reason = self.screen.check(y)
        self.rejected += not ok
        return ok, reason

    def reset_screen(self) -> None:
        self.screen.reset()
        self.rejected = 0


class PlantNode(Node):
    """The plant of the stack behind the lock-step driver."""

    def __init__(self) -> None:
        super().__init__('plant')
        name = self.declare_parameter(
            'plant',
            'stirred_tank',
            ParameterDescriptor(
                description=f'plant model: {", ".join(PLANT_NAMES)}', read_only=True
            ),
        ).value
        base = default_plant(name)
        self.params = ConfigParameters(
            self,
            base.config,
            metadata=node_metadata('plant', base.config, live=live_fields(base)),
            on_change=self._retune,
        )
        self.plant = make_live_plant(name, self.params.config)
        self.lockstep = ConfigParameters(
            self,
            LockstepConfig(
                sample_time_s=self.plant.sample_time_s,
                input_stamps=('u:controller/done',),
                ack_topics=('scenario/done',),
            ),
            prefix='lockstep.',
        )
        self.injector = SensorFaultInjector()
        self.fault_params = ConfigParameters(
            self, SensorFault(), prefix='fault.', on_change=self.injector.set
        )
        self.screen_params = ConfigParameters(
            self, ScreenConfig(), prefix='screen.', on_change=self._retune_screen
        )
        self.guard = (
            MeasurementGuard(self.screen_params.config)
            if self.screen_params.config.enabled
            else None
        )
        self._last_warn = 0.0
        self.sample = self.plant.reset()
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
        self.driver = LockstepPlantDriver(
            self,
            self.lockstep.config,
            publish_outputs=self._publish,
            apply_inputs=self._apply,
            initial_inputs={'u': self.sample.u_applied},
        )
        self.driver.publishers.update({'y': self.y_pub, 'u_applied': self.u_pub})
        if self.model_pub is not None:
            self.driver.publishers['plant/true_model'] = self.model_pub

    def _retune(self, config: object) -> None:
        self.plant.retune(config)

    def _retune_screen(self, config: ScreenConfig) -> None:
        if self.guard is not None:
            self.guard.retune(config)

    def _measurement(self, t: int, y: float) -> tuple[float, dict[str, float]]:
        """The published y(t) (fault applied, NaN when the screen rejects it) and the extra
        signal columns; each fault and rejection goes to ``/diagnostics``."""
        raw, faulty = self.injector.apply(y)
        ok, reason = (True, '') if self.guard is None else self.guard.check_measurement(raw)
        if faulty or not ok:
            what = f'sample {t}: reading {raw!r}' + (' (injected fault)' if faulty else '')
            msg = f'{what}: rejected, {reason}; y published as NaN' if not ok else what
            self.driver.report(
                DiagnosticStatus.WARN,
                msg,
                {
                    'sample': str(t),
                    'y_raw': repr(raw),
                    'reason': reason,
                    'rejected': str(not ok),
                    'fault': self.injector.fault.mode if faulty else '',
                },
                name='measurement',
            )
            now = time.monotonic()
            if now - self._last_warn > 1.0:  # a throttled log; the diagnostics carry each one
                self._last_warn = now
                self.get_logger().warning(msg)
        self.driver.extra_stats.update(
            faults_injected=str(self.injector.injected),
            measurements_rejected=str(self.guard.rejected if self.guard else 0),
        )
        if self.guard is None:
            return raw, {}
        extra = {'y_raw': raw, 'y_rejected': 0.0 if ok else 1.0, 'fault': float(faulty)}
        return (raw if ok else math.nan), extra

    def _publish(self, t: int) -> None:
        sample = self.sample
        y, extra = self._measurement(t, sample.y)
        self.y_pub.publish(Float64(data=y))
        self.u_pub.publish(Float64(data=sample.u_applied))
        signals = {**sample.signals, **extra}
        self.signals_pub.publish(float_array([(k, [v]) for k, v in signals.items()]))
        if self.model_pub is not None:
            self.model_pub.publish(float_array(true_model_parts(*self.plant.true_model(t))))
        for key, pub in self.disturbance_pubs.items():
            pub.publish(Float64(data=float(sample.signals.get(key, 0.0))))

    def _apply(self, t: int, inputs: Mapping[str, float]) -> None:
        self.sample = self.plant.step(inputs['u'])


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``plant_node``: ``plant_node --ros-args --params-file params/x.yaml``."""
    return run_node(PlantNode, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
