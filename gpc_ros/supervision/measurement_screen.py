"""Measurement screening (10.1.2.1, "detecting and eliminating erroneous measurements"): the
velocity-limit filter with frozen and non-finite detection (:class:`MeasurementScreen`) and
a plant wrapped by a screen (:class:`ScreenedPlant`). The plant's fault-and-screen chain is
:mod:`gpc_ros.supervision.screen`.
"""

from __future__ import annotations

import math
from typing import Protocol

from gpc_ros.core.contracts import Plant, PlantSample

__all__ = ['MeasurementScreen', 'Screen', 'ScreenedPlant']

# ------------------------------------------------------------------------------------------
# Measurement screening (10.1.2.1: "detecting and eliminating erroneous measurements")


class MeasurementScreen:
    """Velocity-limit filter, frozen and non-finite detection for the measurement.

    ``check(y)`` is called once per sample with the raw measurement and returns
    ``(ok, reason)``. A rejected value must not be acted on: the loop passes NaN instead, so
    the controller holds its output and the estimator holds and pauses learning
    (:class:`ScreenedPlant` does exactly that).
    """

    def __init__(
        self,
        *,
        max_rate: float | None = None,
        outlier_max_consecutive: int = 3,
        frozen_samples: int | None = None,
    ) -> None:
        self.max_rate = max_rate
        self.outlier_max_consecutive = outlier_max_consecutive
        self.frozen_samples = frozen_samples
        self.reset()

    def reset(self) -> None:
        self._last_good: float | None = None
        self._outliers = 0
        self._last_raw: float | None = None
        self._same = 0
        self.rejected = 0

    def check(self, y: float) -> tuple[bool, str]:
        """Screen ``y(t)``; ``(False, reason)`` for a value that must not be used."""
        try:
            value = float(y)
        except (TypeError, ValueError):
            self.rejected += 1
            return False, f'not a number: {y!r}'
        if not math.isfinite(value):
            self.rejected += 1
            return False, f'non-finite measurement {value!r}'
        if self.frozen_samples is not None:
            self._same = self._same + 1 if value == self._last_raw else 1
            self._last_raw = value
            if self._same >= self.frozen_samples:
                self.rejected += 1
                return False, f'frozen measurement: {value!r} unchanged for {self._same} samples'
        if self.max_rate is not None and self._last_good is not None:
            jump = abs(value - self._last_good)
            if jump > self.max_rate:
                self._outliers += 1
                if self._outliers < self.outlier_max_consecutive:
                    self.rejected += 1
                    return False, (
                        f'outlier: |Δy| = {jump:.4g} > max_rate {self.max_rate:.4g} '
                        f'(velocity limit, {self._outliers} in a row)'
                    )
                self._outliers = 0
                self._last_good = value
                return True, f'accepted a jump of {jump:.4g} after repeated outliers'
        self._outliers = 0
        self._last_good = value
        return True, ''

    def check_measurement(self, y: float) -> tuple[bool, str]:
        """Alias of :meth:`check` (the :class:`Screen` protocol)."""
        return self.check(y)

    def reset_screen(self) -> None:
        """Alias of :meth:`reset` (the :class:`Screen` protocol)."""
        self.reset()


class Screen(Protocol):
    """What :class:`ScreenedPlant` needs: a per-sample check and a reset."""

    def check_measurement(self, y: float) -> tuple[bool, str]: ...

    def reset_screen(self) -> None: ...


class ScreenedPlant:
    """A plant whose measurement passes a screen; rejected values reach the loop as NaN.

    The raw value is kept in the signal ``y_raw`` and ``y_rejected`` is 1.0 for a rejected
    sample, so the loop holds the control and the estimator suspends learning
    (:meth:`gpc_ros.control.control_law.IncrementalController.step`,
    :mod:`gpc_ros.estimation.recursive`).
    ``screen`` is a :class:`MeasurementScreen` or a :class:`Supervisor`.
    """

    def __init__(self, plant: Plant, screen: Screen) -> None:
        self.plant = plant
        self.screen = screen
        self.reasons: list[tuple[int, str]] = []
        self._t = 0

    @property
    def sample_time_s(self) -> float:
        return self.plant.sample_time_s

    def _screened(self, sample: PlantSample) -> PlantSample:
        ok, reason = self.screen.check_measurement(sample.y)
        signals = {**sample.signals, 'y_raw': sample.y, 'y_rejected': 0.0 if ok else 1.0}
        if not ok:
            self.reasons.append((self._t, reason))
        self._t += 1
        y = sample.y if ok else math.nan
        return PlantSample(y=y, u_applied=sample.u_applied, signals=signals)

    def reset(self) -> PlantSample:
        self._t = 0
        self.reasons.clear()
        self.screen.reset_screen()
        return self._screened(self.plant.reset())

    def step(self, u: float) -> PlantSample:
        return self._screened(self.plant.step(u))
