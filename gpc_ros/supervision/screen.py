"""Measurement faults and screening: what the plant node does to each reading (ROS-free).

Thesis 10.1.2.1, "detecting and eliminating erroneous measurements": the measurement enters the
loop at the plant, so the plant owns both the injected sensor faults and the screen. The plant
node (:mod:`gpc_ros.nodes.plant_node`) and the in-process loop
(:class:`gpc_ros.scenario.plant.LivePlant`,
through :func:`gpc_ros.scenario.stack.build_stack`) run the same :class:`MeasurementChain`, so a
run with
injected faults gives the same samples in both.

* ``fault.*`` (:class:`SensorFault`) corrupts the reading from the next sample on, for
  ``fault.samples`` samples (0: until ``fault.mode`` is set back to ``none``): ``nan``, ``inf``
  (the sign of ``fault.value``), ``value`` (the reading is ``fault.value``: an out-of-range
  thermocouple), ``offset`` (reading + ``fault.value``: a spike) or ``frozen`` (the reading
  stays at the last one, bit for bit). Setting any ``fault.*`` parameter (re)starts the fault
  with the current values: set the value and duration first, the mode last.
* ``screen.*`` (:class:`ScreenConfig`, off unless ``screen.enabled``) checks every reading:
  non-finite, outside ``(screen.y_min, screen.y_max)`` (a thermocouple clipped at the end of its
  span reads exactly the end, which is out of range), frozen for ``screen.frozen_samples``
  samples, or a jump above ``screen.max_rate`` (the velocity limit of
  :class:`gpc_ros.supervision.measurement_screen.MeasurementScreen`). A rejected reading goes on as
  NaN, so
  the
  controller holds its output and the estimator holds and pauses learning. With the screen on,
  the plant's signals have three more columns: ``y_raw`` (the reading, fault included),
  ``y_rejected`` (1.0 when rejected) and ``fault`` (1.0 while a fault is injected).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from gpc_ros.core.settings import apply_values
from gpc_ros.supervision.measurement_screen import MeasurementScreen

__all__ = [
    'FAULT_MODES',
    'MEASUREMENT_PREFIXES',
    'Measurement',
    'MeasurementChain',
    'MeasurementConfig',
    'MeasurementGuard',
    'ScreenConfig',
    'SensorFault',
    'SensorFaultInjector',
]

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
    """The plant node's screen: a span check plus
    :class:`gpc_ros.supervision.measurement_screen.MeasurementScreen`
    (non-finite, frozen, velocity limit). Implements the ``Screen`` protocol of
    :class:`gpc_ros.supervision.measurement_screen.ScreenedPlant`, so the same checks run
    in-process."""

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


MEASUREMENT_PREFIXES = ('fault.', 'screen.')
"""Parameter name prefixes of :class:`MeasurementConfig` (the plant node's ``fault.*`` and
``screen.*``)."""


@dataclass(frozen=True, slots=True)
class MeasurementConfig:
    """The plant's measurement settings: ``fault.*`` and ``screen.*`` parameters."""

    fault: SensorFault = field(default_factory=SensorFault)
    screen: ScreenConfig = field(default_factory=ScreenConfig)


@dataclass(frozen=True, slots=True)
class Measurement:
    """One reading through the chain: what the loop gets and what happened to it."""

    y: float
    """The value passed on (the reading, NaN when the screen rejected it)."""
    raw: float
    """The reading, fault included."""
    faulty: bool
    """A fault was injected into this reading."""
    ok: bool
    """The screen accepted the reading (True without a screen)."""
    reason: str
    """The screen's reason ('' when accepted without remark)."""
    fault_mode: str = ''
    """The injected fault's mode ('' when none)."""

    @property
    def event(self) -> bool:
        """True when the reading was corrupted or rejected (the node reports it)."""
        return self.faulty or not self.ok


class MeasurementChain:
    """Fault injection, then the screen: ``measure(y)`` once per sample.

    Parameters
    ----------
    config
        The fault and the screen settings at the start; the screen exists only when
        ``config.screen.enabled`` (read-only: it cannot be switched on or off while running).
    """

    def __init__(self, config: MeasurementConfig | None = None) -> None:
        self.config = config or MeasurementConfig()
        self.injector = SensorFaultInjector(self.config.fault)
        self.guard = MeasurementGuard(self.config.screen) if self.config.screen.enabled else None

    @property
    def screened(self) -> bool:
        return self.guard is not None

    @property
    def rejected(self) -> int:
        """Readings the screen rejected so far."""
        return self.guard.rejected if self.guard is not None else 0

    @property
    def injected(self) -> int:
        """Readings a fault corrupted so far."""
        return self.injector.injected

    def set_fault(self, fault: SensorFault) -> None:
        """Start ``fault`` with the next reading (``mode='none'`` ends any fault)."""
        self.config = MeasurementConfig(fault=fault, screen=self.config.screen)
        self.injector.set(fault)

    def retune_screen(self, screen: ScreenConfig) -> None:
        """New screen thresholds from the next reading (the screen's history is kept).

        Raises
        ------
        ValueError
            If ``screen.enabled`` would change.
        """
        if screen.enabled != self.config.screen.enabled:
            msg = f'screen.enabled: read-only while running, got {screen.enabled!r}'
            raise ValueError(msg)
        self.config = MeasurementConfig(fault=self.config.fault, screen=screen)
        if self.guard is not None:
            self.guard.retune(screen)

    def apply(self, values: Mapping[str, object]) -> None:
        """Set ``fault.*`` / ``screen.*`` parameter values (as the node's parameter service
        does: every ``fault.*`` set (re)starts the fault with the new values).

        Raises
        ------
        ValueError
            Naming the parameter and the value, for a value the configs reject.
        """
        new: MeasurementConfig = apply_values(self.config, values)
        if any(name.startswith('screen.') for name in values):
            self.retune_screen(new.screen)
        if any(name.startswith('fault.') for name in values):
            self.set_fault(new.fault)

    def measure(self, y: float) -> Measurement:
        """The reading ``y`` with the fault applied and screened."""
        raw, faulty = self.injector.apply(y)
        ok, reason = (True, '') if self.guard is None else self.guard.check_measurement(raw)
        return Measurement(
            y=raw if ok else math.nan,
            raw=raw,
            faulty=faulty,
            ok=ok,
            reason=reason,
            fault_mode=self.injector.fault.mode if faulty else '',
        )

    def signals(self, m: Measurement) -> dict[str, float]:
        """The extra signal columns of a reading (only with the screen on)."""
        if self.guard is None:
            return {}
        return {'y_raw': m.raw, 'y_rejected': 0.0 if m.ok else 1.0, 'fault': float(m.faulty)}
