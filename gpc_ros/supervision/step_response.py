"""Servo measurement for the performance tuner (10.2.1): the 63 % rise time and the overshoot
after a setpoint change, measured by a fitted second-order step response (or raw), and the
error decay ratio during regulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    'ServoMeasurement',
    'StepFit',
    'decay_ratio',
    'fit_step_response',
    'raw_step_measures',
    'second_order_step',
]

# ------------------------------------------------------------------------------------------
# Servo measurement: rise time and overshoot


def second_order_step(
    k: npt.ArrayLike, gain: float, zeta: float, omega: float, delay: float
) -> npt.NDArray[np.float64]:
    """Unit-step response ``K s(k - θ)`` of ``K ω²/(s² + 2ζωs + ω²) e^{-θs}`` (time in samples).

    Underdamped ``1 - e^{-ζωτ}(cos ω_d τ + ζ/sqrt(1-ζ²) sin ω_d τ)``, critically damped
    ``1 - e^{-ωτ}(1 + ωτ)`` and overdamped ``1 + (r2 e^{r1τ} - r1 e^{r2τ})/(r1 - r2)``.
    """
    tau = np.maximum(np.asarray(k, dtype=float) - delay, 0.0)
    if abs(zeta - 1.0) < 1e-6:
        s = 1.0 - np.exp(-omega * tau) * (1.0 + omega * tau)
    elif zeta < 1.0:
        wd = omega * math.sqrt(1.0 - zeta * zeta)
        s = 1.0 - np.exp(-zeta * omega * tau) * (
            np.cos(wd * tau) + zeta / math.sqrt(1.0 - zeta * zeta) * np.sin(wd * tau)
        )
    else:
        root = math.sqrt(zeta * zeta - 1.0)
        r1, r2 = -omega * (zeta - root), -omega * (zeta + root)
        s = 1.0 + (r2 * np.exp(r1 * tau) - r1 * np.exp(r2 * tau)) / (r1 - r2)
    return np.asarray(gain * s, dtype=float)


@dataclass(frozen=True, slots=True)
class StepFit:
    """A second-order-plus-delay fit of a normalised step response.

    ``gain``, ``zeta``, ``omega`` (rad/sample), ``delay`` (samples); ``rms`` residual in units of
    the normalised response; ``ok`` False when the fit failed (non-finite or no convergence).
    """

    gain: float
    zeta: float
    omega: float
    delay: float
    rms: float
    ok: bool


def fit_step_response(k: npt.ArrayLike, r: npt.ArrayLike) -> StepFit:
    """Least-squares fit of :func:`second_order_step` to a normalised step response.

    Parameters
    ----------
    k
        Sample times since the setpoint step.
    r
        Normalised response ``(y - w_old)/(w_new - w_old)``; non-finite entries are ignored.

    Notes
    -----
    The thesis measured the overshoot at the first peak and found it noise-sensitive; it
    proposed "fitting a curve" (10.3.2, L3969). The peak of a noisy response is biased upward
    (the largest of several noisy samples near the peak) and scatters with the full noise
    σ. A fit of the four parameters ``(K, ζ, ω, θ)`` to every sample of the window averages
    the noise over the whole transient, and a second-order model is the form the thesis
    itself uses to relate overshoot and rise time (4.4.5-4.4.9). Multi-start (three damping
    values) because the cost has local minima in ζ.
    """
    kk = np.asarray(k, dtype=float)
    rr = np.asarray(r, dtype=float)
    good = np.isfinite(kk) & np.isfinite(rr)
    kk, rr = kk[good], rr[good]
    bad = StepFit(math.nan, math.nan, math.nan, math.nan, math.nan, ok=False)
    if kk.size < 6 or not np.all(np.abs(rr) < 1e6):
        return bad
    span = float(kk.max())

    def residual(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        out: npt.NDArray[np.float64] = second_order_step(kk, x[0], x[1], x[2], x[3]) - rr
        return out

    from scipy.optimize import least_squares  # noqa: PLC0415 - lazy: 0.5 s at import, nodes start faster

    lo = np.array([0.2, 0.05, 0.02, 0.0])
    hi = np.array([3.0, 3.0, 3.0, max(span / 2.0, 1.0)])
    best: Any = None
    for zeta0 in (0.4, 0.7, 1.5):
        x0 = np.array([1.0, zeta0, 3.0 / max(span / 3.0, 1.0), 0.5])
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        try:
            res = least_squares(residual, x0, bounds=(lo, hi), method='trf', max_nfev=400)
        except (ValueError, FloatingPointError):
            continue
        if np.all(np.isfinite(res.x)) and (best is None or res.cost < best.cost):
            best = res
    if best is None:
        return bad
    rms = math.sqrt(2.0 * best.cost / kk.size)
    g, z, om, d = (float(v) for v in best.x)
    return StepFit(gain=g, zeta=z, omega=om, delay=d, rms=rms, ok=math.isfinite(rms))


def raw_step_measures(k: npt.ArrayLike, r: npt.ArrayLike) -> tuple[float, float]:
    """Rise time (samples) at the first 63 % crossing and the first-peak overshoot.

    The thesis measurement [RECON, digest 1.12]: the crossing is interpolated linearly
    between samples (inf when not reached); the overshoot is ``max(r) - 1`` (0 if negative).
    """
    kk = np.asarray(k, dtype=float)
    rr = np.asarray(r, dtype=float)
    good = np.isfinite(kk) & np.isfinite(rr)
    kk, rr = kk[good], rr[good]
    if kk.size < 2:
        return math.inf, math.nan
    rise = math.inf
    above = np.nonzero(rr >= 0.63)[0]
    if above.size:
        i = int(above[0])
        if i == 0:
            rise = float(kk[0])
        else:
            r0, r1 = rr[i - 1], rr[i]
            rise = float(kk[i - 1] + (0.63 - r0) / (r1 - r0) * (kk[i] - kk[i - 1]))
    return rise, max(0.0, float(rr.max()) - 1.0)


def _fit_measures(fit: StepFit, span: float) -> tuple[float, float]:
    """Rise time and overshoot of the fitted curve within ``[0, span]`` samples."""
    grid = np.linspace(0.0, span, int(span * 50) + 1)
    curve = second_order_step(grid, fit.gain, fit.zeta, fit.omega, fit.delay)
    above = np.nonzero(curve >= 0.63)[0]
    rise = float(grid[above[0]]) if above.size else math.inf
    return rise, max(0.0, float(curve.max()) - 1.0)


@dataclass(frozen=True, slots=True)
class ServoMeasurement:
    """Performance measured over the window after one setpoint change.

    ``rise_time_s`` and ``overshoot`` are the values the tuner uses (fitted or raw, as
    configured); the ``raw_`` values are the thesis' first-crossing and first-peak values.
    A rise time of inf means the 63 % level was not reached within the window.
    """

    sample: int
    step: float
    rise_time_s: float
    overshoot: float
    raw_rise_time_s: float
    raw_overshoot: float
    method: str
    fit_rms: float


def decay_ratio(e: npt.ArrayLike, *, smooth: int = 3) -> float:
    """Error decay ratio of a load response (10.2.1.2), [RECON].

    The error is smoothed by a centred moving average of ``smooth`` samples; p1 is the largest
    ``|e|``, p2 the next extremum of opposite sign and p3 the next of the same sign as p1.
    Returns ``|p3|/|p1|`` (the quarter-decay definition), ``(|p2|/|p1|)²`` if p3 is missing,
    and 0 for a response that does not cross zero (overdamped).
    """
    x = np.asarray(e, dtype=float)
    x = x[np.isfinite(x)]
    if x.size < 3:
        return math.nan
    if smooth > 1 and x.size > smooth:
        x = np.convolve(x, np.ones(smooth) / smooth, mode='valid')
    i1 = int(np.argmax(np.abs(x)))
    p1 = float(x[i1])
    if p1 == 0.0:
        return 0.0
    sign = math.copysign(1.0, p1)
    rest = x[i1 + 1 :] * sign  # positive for the sign of p1
    cross = np.nonzero(rest < 0.0)[0]
    if cross.size == 0:
        return 0.0
    after = rest[cross[0] :]
    i2 = int(np.argmin(after))
    p2 = float(after[i2])
    tail = after[i2 + 1 :]
    back = np.nonzero(tail > 0.0)[0]
    if back.size:
        p3 = float(tail[back[0] :].max())
        return max(0.0, p3 / abs(p1))
    return (p2 / p1) ** 2
