"""The stepping contract shared by the in-process simulator and the ROS nodes.

Every block is a plain Python object with ``reset()`` and one step method; the simulator and
the nodes call the same objects in the same order, so a distributed run can be compared with
an in-process run sample by sample.

Order of one sample ``t`` (the loop of :mod:`gpc_ros.sim.simulator` and of the node stack):

1. the plant has produced the measurement ``y(t)`` (and reports ``u_applied(t-1)``);
2. ``estimator.update(u_applied(t-1), y(t), setpoint=w(t))`` returns a :class:`ModelEstimate`;
3. ``controller.set_model(A_hat, B_hat)`` when the estimate is accepted (self-tuning);
4. ``controller.step(w(t), y(t), u_applied=u_applied(t-1))`` returns ``u(t)``;
5. ``supervisor.observe(w(t), y(t), u(t))`` may return tuning changes for the controller,
   applied from the next sample on;
6. ``plant.step(u(t))`` holds ``u(t)`` over one sample and returns ``y(t+1)``.

Polynomials follow :mod:`gpc_ros.core.poly`: ascending powers of q^-1, ``A y(t) = B u(t-1)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from gpc_ros.core.poly import Poly


@dataclass(frozen=True, slots=True)
class PlantSample:
    """What a plant reports after one sample.

    Attributes
    ----------
    y
        Measured output ``y(t+1)`` (noise included, in the plant's units).
    u_applied
        The control value the actuator actually held over the sample (after saturation).
    signals
        Further named signals (disturbances, true output, flows), all floats.
    """

    y: float
    u_applied: float
    signals: Mapping[str, float] = field(default_factory=dict)


@runtime_checkable
class Plant(Protocol):
    """A sampled process: ``step(u)`` holds ``u`` for one sample time."""

    @property
    def sample_time_s(self) -> float: ...

    def reset(self) -> PlantSample:
        """Return to the initial state and report ``y(0)``."""
        ...

    def step(self, u: float) -> PlantSample:
        """Hold ``u`` for one sample and report ``y(t+1)``."""
        ...


@dataclass(frozen=True, slots=True)
class ModelEstimate:
    """An estimated CARIMA model ``A y(t) = B u(t-1) + C xi(t)/Δ`` and estimator health.

    ``accepted`` is False when the parameter-estimation supervisor rejected the update; then
    ``A``, ``B`` hold the last good model and ``reason`` says why.
    """

    A: Poly
    B: Poly
    C: Poly = field(default_factory=lambda: np.array([1.0]))
    accepted: bool = True
    reason: str = ''
    prediction_error: float = 0.0
    trace: float = 0.0
    forgetting_factor: float = 1.0
    condition: float = 1.0


@runtime_checkable
class Estimator(Protocol):
    def reset(self) -> None: ...

    def update(self, u: float, y: float, *, setpoint: float | None = None) -> ModelEstimate:
        """Take ``u_applied(t-1)`` and ``y(t)``; return the current model."""
        ...


@runtime_checkable
class Controller(Protocol):
    def reset(self) -> None: ...

    def set_model(self, A: Poly, B: Poly) -> None:
        """Redesign the law for a new model; the control state is kept."""
        ...

    def step(self, w: float, y: float, *, u_applied: float | None = None) -> float:
        """Return ``u(t)`` for setpoint ``w(t)`` and measurement ``y(t)``."""
        ...
