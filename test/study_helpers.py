"""Shared pieces of the thesis-study tests: plant wrappers and the measures they assert on.

The wrappers follow :class:`gpc_ros.core.contracts.Plant`; they change what the wrapped plant sees
or reports at given samples, which the loop's :class:`gpc_ros.sim.simulator.Event` cannot do for a
plant without a ``retune`` (disturbances and operating conditions are plant attributes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from gpc_ros.core.contracts import Plant, PlantSample
from gpc_ros.sim.simulator import Record

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PlantChange:
    """Set attribute ``name`` of the wrapped plant to ``value`` before the step of ``sample``.

    ``sample`` counts ``step`` calls: the change acts on the step ``y(t) -> y(t+1)`` of
    ``t = sample``, so a ``d_y`` change shows in ``y(sample + 1)``.
    """

    sample: int
    name: str
    value: float | bool | int


class ScheduledPlant:
    """A plant whose attributes (disturbances, flow, thermocouple) change on a schedule."""

    def __init__(self, plant: Plant, changes: Sequence[PlantChange] = ()) -> None:
        self.inner = plant
        self.changes = sorted(changes, key=lambda c: c.sample)
        self._t = 0
        self._next = 0

    @property
    def sample_time_s(self) -> float:
        return self.inner.sample_time_s

    def reset(self) -> PlantSample:
        self._t = 0
        self._next = 0
        return self.inner.reset()

    def step(self, u: float) -> PlantSample:
        while self._next < len(self.changes) and self.changes[self._next].sample <= self._t:
            change = self.changes[self._next]
            setattr(self.inner, change.name, change.value)
            self._next += 1
        self._t += 1
        return self.inner.step(u)


class CorruptedMeasurement:
    """Reports ``value`` instead of ``y`` at the given samples (``y(sample)`` as the loop sees it).

    With ``value=None`` the previous reported ``y`` is repeated instead (a held sample), which is
    the reference a non-finite sample must be equivalent to.
    """

    def __init__(self, plant: Plant, samples: Sequence[int], value: float | None) -> None:
        self.inner = plant
        self.samples = frozenset(samples)
        self.value = value
        self._t = 0
        self._last_y = math.nan

    @property
    def sample_time_s(self) -> float:
        return self.inner.sample_time_s

    def _report(self, sample: PlantSample) -> PlantSample:
        y = sample.y
        if self._t in self.samples:
            y = self._last_y if self.value is None else self.value
        else:
            self._last_y = y
        return PlantSample(y=y, u_applied=sample.u_applied, signals=sample.signals)

    def reset(self) -> PlantSample:
        self._t = 0
        return self._report(self.inner.reset())

    def step(self, u: float) -> PlantSample:
        self._t += 1
        return self._report(self.inner.step(u))


def step_samples(w: FloatArray) -> list[int]:
    """Samples at which the setpoint changes."""
    return [int(i) for i in np.flatnonzero(np.diff(w)) + 1]


def iae(rec: Record, start: int, stop: int) -> float:
    """Integral of ``|w - y|`` over samples ``start .. stop - 1`` (sum times T_s = 1 sample)."""
    return float(np.sum(np.abs(rec.w[start:stop] - rec.y[start:stop])))


def iae_per_step(rec: Record, length: int) -> dict[int, float]:
    """IAE of each setpoint step over the ``length`` samples that follow it, per unit step.

    Dividing by ``|Δw|`` makes steps of different sizes and directions comparable.
    """
    out: dict[int, float] = {}
    for s in step_samples(rec.w):
        size = abs(rec.w[s] - rec.w[s - 1])
        out[s] = iae(rec, s, min(s + length, rec.w.size)) / size
    return out


def theta_array(rec: Record) -> FloatArray:
    """Estimates per sample as rows ``[a1 .. a_na, b0 .. b_nb]`` (the leading 1 of A dropped)."""
    return np.array([[*A[1:], *B] for A, B in rec.theta], dtype=float)


def rise_time_63(rec: Record, start: int, stop: int) -> float:
    """Samples from a setpoint step at ``start`` until ``y`` first covers 63 % of the step."""
    w0, w1 = rec.w[start - 1], rec.w[start]
    y0 = rec.y[start - 1]
    target = y0 + 0.63 * (w1 - y0)
    sign = math.copysign(1.0, w1 - w0)
    seg = rec.y[start:stop]
    hit = np.flatnonzero(sign * (seg - target) >= 0.0)
    return float(hit[0]) if hit.size else math.inf


def saturated_fraction(rec: Record, u_min: float, u_max: float, start: int = 0) -> float:
    """Fraction of samples from ``start`` on with the applied input at a limit."""
    u = rec.u_applied[start:]
    return float(np.mean((u <= u_min + 1e-9) | (u >= u_max - 1e-9)))


def longest_run(mask: npt.NDArray[np.bool_]) -> int:
    """Length of the longest run of True in ``mask``."""
    best = run = 0
    for m in mask:
        run = run + 1 if m else 0
        best = max(best, run)
    return best
