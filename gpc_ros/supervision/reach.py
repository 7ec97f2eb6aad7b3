"""What a servo knob can reach on the current model: the supervisor's judgement of a target.

The performance supervisor (thesis 10.2) moves one servo knob by the adjustment law (10.2.2).
A target outside the knob's range cannot be met by any value of the knob, and the law then
walks the knob to its clamp (issue 15: a 80 s rise-time target on the stirred tank, whose
slowest Output Horizon response on the model rises in about 48 s). This module computes the
range on the model the controller uses, so the supervisor can say so and hold the knob at
the nearest end instead.

Output Horizon (4.2): N1 = 1, NU = 1, λ = 0; N2 runs from N_min (4.2.6, and at least the dead
time + 1) toward mean-level control (Appendix A: as N2 → ∞ the closed-loop poles tend to the
model's open-loop poles), so the 63 % rise time of the nominal servo response runs from the
fastest value at the lowest admissible N2 to the mean-level value. The response is computed
on the model itself (plant = model, ``y/w = q^-1 B R/Φ``, 2.3.15); C_c leaves it unchanged.

ROS-free; imports the control laws (:mod:`gpc_ros.control.gpc`) and ``gpc_ros.core``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpc_ros.control.control_law import DesignError
from gpc_ros.control.gpc import design_gpc, minimum_horizon
from gpc_ros.core.poly import DELTA, Poly, add, lfilter_ic, mul, shift

__all__ = ['KnobRange', 'dead_time', 'n2_floor', 'oh_range', 'oh_rise_time_samples']

#: Samples of the nominal servo response computed for one τ63 (a crossing later than this is
#: reported as not reached, inf).
RESPONSE_SAMPLES = 600
#: The model explains a measured τ63 within this fraction beyond its range (the ±20 % within
#: which a target counts as met).
MODEL_AGREEMENT = 0.2


def first_crossing(r: np.ndarray, level: float = 0.63) -> float:
    """Samples from the step to the first crossing of ``level`` (linear interpolation), inf."""
    above = np.nonzero(r >= level)[0]
    if not above.size:
        return math.inf
    i = int(above[0])
    if i == 0:
        return 0.0
    r0, r1 = float(r[i - 1]), float(r[i])
    return (i - 1) + (level - r0) / (r1 - r0)


def dead_time(B: Poly) -> int:
    """Leading zeros of B (``B u(t-1)``: a zero b0 is one more sample of dead time)."""
    nonzero = np.flatnonzero(np.abs(np.asarray(B, dtype=float)) > 0.0)
    return int(nonzero[0]) if nonzero.size else 0


def n2_floor(A: Poly, B: Poly, low: int) -> int:
    """The lowest admissible N2: ``max(low, N_min of 4.2.6, dead time + 1)``."""
    n_min = minimum_horizon(np.asarray(A, dtype=float), np.asarray(B, dtype=float))
    return max(low, n_min or 1, dead_time(B) + 1)


def oh_rise_time_samples(A: Poly, B: Poly, config: Any, n2: int) -> float:
    """τ63 in samples of the nominal OH servo response at horizon ``n2`` (inf: not reached).

    ``config`` is the controller's :class:`gpc_ros.gpc.GPCConfig`; only N2 is replaced. The
    response is ``y/w = q^-1 B R/Φ``, ``Φ = T A Δ + q^-1 B S`` (2.3.15), on the model.
    """
    cfg = dataclasses.replace(config, n2=int(n2), n1=min(config.n1, int(n2)))
    law = design_gpc(A, B, cfg).law
    phi = add(mul(law.T, A, DELTA), shift(mul(B, law.S), 1))  # Φ = TAΔ + q^-1 BS (5.1.2)
    step = lfilter_ic(shift(mul(B, law.R), 1), phi, np.ones(RESPONSE_SAMPLES))  # (2.3.15)
    if not np.all(np.isfinite(step)):
        return math.inf
    # the response of t = 0 is y(0): the setpoint step at t = 0 acts on y(1) at the earliest
    return first_crossing(np.asarray(step, dtype=float))


@dataclass(frozen=True)
class KnobRange:
    """The rise times a servo knob reaches on the current model.

    Attributes
    ----------
    knob
        ``'n2'`` (OH).
    fast_knob, slow_knob
        Knob values at the ends, where a target beyond them is held (the nearest end): the
        fastest τ63 (lowest admissible N2) and the slowest within the clamp (the smallest N2
        that gives it; docs/supervisor.md says why not a knee below it).
    fast_rise_s, slowest_rise_s
        τ63 (seconds) at those values.
    floor
        The lowest admissible knob value (N2 >= max(N_min, dead time + 1, clamp)).
    """

    knob: str
    fast_knob: float
    slow_knob: float
    fast_rise_s: float
    slowest_rise_s: float
    floor: float

    def hold(self, target_s: float, measured_s: float) -> tuple[float, str] | None:
        """``(knob value to hold, why)`` when ``target_s`` is out of reach, else None.

        Out of reach: the target lies outside the range, the measured τ63 lies on the same
        side of the target (the adjustment law would push the knob toward that end), and the
        model explains the measurement: the measured τ63 is within :data:`MODEL_AGREEMENT`
        of the range (a measurement beyond the model's slowest or fastest response means the
        model is wrong there, and the law, not the model, decides).
        """
        tol = 1.0 + MODEL_AGREEMENT
        slow_side = measured_s < target_s and measured_s <= tol * self.slowest_rise_s
        fast_side = measured_s > target_s and measured_s >= self.fast_rise_s / tol
        if target_s > self.slowest_rise_s and slow_side:
            return self.slow_knob, (
                f'target out of reach: τ63 {target_s:.4g} s > {self.slowest_rise_s:.4g} s, the '
                f'slowest OH gives on this model; holding N2 at {self.slow_knob:g}'
            )
        if target_s < self.fast_rise_s and fast_side:
            return self.fast_knob, (
                f'target out of reach: τ63 {target_s:.4g} s < {self.fast_rise_s:.4g} s, the '
                f'fastest OH gives on this model (N2 >= {self.floor:g}, N_min and dead time); '
                f'holding N2 at {self.fast_knob:g}'
            )
        return None


def oh_range(
    A: Poly, B: Poly, config: Any, n2_bounds: tuple[int, int], sample_time_s: float
) -> KnobRange | None:
    """The OH rise-time range over the admissible N2 on the model ``(A, B)``; None if unknown.

    Every N2 from the floor (:func:`n2_floor`) to the clamp is designed (at most 500): the
    rise time need not be monotonic in N2. None when no design succeeds or none rises.
    """
    lo = n2_floor(A, B, n2_bounds[0])
    hi = max(lo, n2_bounds[1])
    rises: list[tuple[int, float]] = []
    for n2 in range(lo, hi + 1):
        try:
            rise = oh_rise_time_samples(A, B, config, n2)
        except (DesignError, ValueError):
            continue
        if math.isfinite(rise):
            rises.append((n2, rise))
    if not rises:
        return None
    fast_n2, fast = min(rises, key=lambda p: p[1])
    slow_n2, slowest = max(rises, key=lambda p: p[1])
    ts = sample_time_s
    return KnobRange(
        knob='n2',
        fast_knob=float(fast_n2),
        slow_knob=float(slow_n2),
        fast_rise_s=fast * ts,
        slowest_rise_s=slowest * ts,
        floor=float(lo),
    )
