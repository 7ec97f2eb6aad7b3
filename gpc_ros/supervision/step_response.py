"""Step-response measures, one definition for the whole project (issue 15 item 3).

The performance tuner (10.2.1), ``gpc-ros run``'s results table and ``gpc-ros bag report``
(:mod:`gpc_ros.sim.metrics`) take the 63 % rise time and the overshoot after a setpoint change
from this module, by one of two measures (:data:`STEP_MEASURES`), on the response normalised
to the step, ``r(k) = (y(k) - w_old)/(w_new - w_old)``:

``'peak'``, the thesis' own measurement (10.2.1, 10.3: "determined from only one point on the
    response curve (the first peak)", L3969; 10.4 observes 100 s after each change, L3975):
    τ63 is the first crossing of 0.63 (linear interpolation between samples), the
    overshoot ``r_peak - 1`` at the first peak after the first crossing of the new setpoint
    (0 without a crossing). The thesis states no noise filter (digest 1.12 [RECON]); ours:
    ``r`` is smoothed by a centred moving average of :data:`PEAK_SMOOTH` samples; with
    ``h = PEAK_BAND σ_s`` (σ_s the noise σ of the smoothed response, measured on the window by
    :func:`noise_sigma`), the setpoint counts as crossed at ``1 - h``, and the first peak is the
    running maximum from there until the response falls ``h`` below it or sets no new maximum
    for :data:`PEAK_HOLD` samples. Without noise (h = 0) this is the first local maximum after
    the first crossing of 1. A noise spike, a later disturbance step or a slow drift is thus
    not the overshoot of the step.
``'fit'``, the fitted curve the thesis proposes (L3969 "fitting a curve"): a least-squares
    second-order-plus-delay step response (:func:`fit_step_response`); τ63 and the overshoot
    are those of the fitted curve. Falls back to ``'peak'`` when the fit fails.

The default (:data:`DEFAULT_STEP_MEASURE`: the supervisor's ``overshoot_method`` and the
results table's) is ``'fit'``, as the thesis itself concludes (10.3.2, L3969, and 10.4.2,
L3989: "the performance tuner over-reacts to noisy overshoot measurements"). On a
critically damped second-order response at the stirred tank's noise (σ 0.6 degC on a 5 degC
step) over the supervisor's 13-sample window, the fit reads an overshoot of 2.5 % on average
(RMS 0.045) where the first peak reads 4.4 % (RMS 0.066), and τ63 with an RMS error of 0.44
samples against 0.52 (test/test_step_measures.py). The first peak stays on offer as the
thesis' own number (``overshoot_method: peak``). docs/supervisor.md ("One overshoot") has
these numbers and the final pole of Figure 10.9 over 10 seeds with each measure.

The decay ratio of a load response (10.2.1.2) is here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
import numpy.typing as npt

__all__ = [
    'DEFAULT_STEP_MEASURE',
    'PEAK_BAND',
    'PEAK_HOLD',
    'PEAK_SMOOTH',
    'RISE_FRACTION',
    'STEP_MEASURES',
    'ServoMeasurement',
    'StepFit',
    'StepMeasure',
    'StepMeasures',
    'decay_ratio',
    'first_peak_measures',
    'fit_step_response',
    'moving_average',
    'noise_sigma',
    'raw_step_measures',
    'second_order_step',
    'step_measures',
]

StepMeasure = Literal['fit', 'peak']
STEP_MEASURES: tuple[str, ...] = get_args(StepMeasure)
DEFAULT_STEP_MEASURE: StepMeasure = 'fit'
"""The supervisor's and the results table's measure (see the module docstring for why)."""

RISE_FRACTION = 0.63
"""The rise-time level: the thesis' "63 % rise time" (10.2.1, L3880). A first-order lag reaches
it at ``-τ ln 0.37 = 0.994 τ``; the supervisor has always used 0.63, and the results table, which
used ``1 - e^-1 = 0.632`` before issue 15, now takes the supervisor's level (0.2 % of the
step apart; the chapter 10 reproductions in the suite rest on 0.63)."""

PEAK_SMOOTH = 3
"""Samples of the centred moving average of the ``'peak'`` measure."""

PEAK_HOLD = 4
"""Samples without a new maximum that end the ``'peak'`` measure's first peak."""

PEAK_BAND = 2.0
"""k of the ``'peak'`` measure's band: the first peak ends where the smoothed response falls
k σ_s below its running maximum."""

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


def moving_average(x: npt.ArrayLike, width: int) -> npt.NDArray[np.float64]:
    """Centred moving average of ``width`` samples (odd; the window shrinks at the ends, so
    the result has the input's length). ``width = 1`` returns the input."""
    xx = np.asarray(x, dtype=float)
    if width < 1 or width % 2 == 0:
        msg = f'width: must be an odd number of samples >= 1, got {width!r}'
        raise ValueError(msg)
    if width == 1 or xx.size == 0:
        return xx.copy()
    half = width // 2
    csum = np.concatenate(([0.0], np.cumsum(xx)))
    idx = np.arange(xx.size)
    lo = np.maximum(idx - half, 0)
    hi = np.minimum(idx + half + 1, xx.size)
    out: npt.NDArray[np.float64] = (csum[hi] - csum[lo]) / (hi - lo)
    return out


def noise_sigma(x: npt.ArrayLike) -> float:
    """The noise σ of a sampled signal, from its second differences.

    ``Δ²x`` of white noise of σ has the standard deviation ``√6 σ``, while a smooth response
    adds little to it; the median absolute deviation (x 1.4826, the normal consistency factor)
    keeps a kink (the step's start) from counting. 0 for fewer than 5 samples.
    """
    xx = np.asarray(x, dtype=float)
    xx = xx[np.isfinite(xx)]
    if xx.size < 5:
        return 0.0
    d2 = np.diff(xx, n=2)
    mad = float(np.median(np.abs(d2 - np.median(d2))))
    return 1.4826 * mad / math.sqrt(6.0)


def _first_crossing(
    kk: npt.NDArray[np.float64], rr: npt.NDArray[np.float64], level: float
) -> float:
    """``k`` of the first crossing of ``level``, linearly interpolated; inf if never reached.
    A relative tolerance keeps a level reached exactly (up to rounding) on its sample."""
    above = np.nonzero(rr >= level * (1.0 - 1e-9))[0]
    if not above.size:
        return math.inf
    i = int(above[0])
    if i == 0 or rr[i] <= level:
        return float(kk[i])
    r0, r1 = rr[i - 1], rr[i]
    return float(kk[i - 1] + (level - r0) / (r1 - r0) * (kk[i] - kk[i - 1]))


def first_peak_measures(
    k: npt.ArrayLike,
    r: npt.ArrayLike,
    *,
    smooth: int = PEAK_SMOOTH,
    band: float = PEAK_BAND,
    sigma: float | None = None,
    rise_fraction: float = RISE_FRACTION,
    hold: int = PEAK_HOLD,
) -> tuple[float, float]:
    """The thesis' measurement (``'peak'``): τ63 (samples) and the first-peak overshoot.

    Parameters
    ----------
    k
        Sample times since the setpoint step.
    r
        Normalised response ``(y - w_old)/(w_new - w_old)``; non-finite entries are ignored.
    smooth
        Samples of the centred moving average applied first (odd; 1: none).
    band
        k of the band ``h = k σ/√smooth``: the setpoint counts as crossed at ``1 - h`` and
        the first peak ends ``h`` below its running maximum (0: the first local maximum
        after the first crossing of 1).
    sigma
        The noise σ of ``r`` (normalised units); None: measured on ``r`` (:func:`noise_sigma`).
    rise_fraction
        The rise-time level (:data:`RISE_FRACTION`).
    hold
        Samples without a new maximum that also end the first peak.

    Returns
    -------
    tuple of float
        The first crossing of ``rise_fraction`` (inf if not reached) and the overshoot
        ``max(0, r_peak - 1)`` at the first peak after the first crossing of ``1 - h`` (0
        without a crossing), both on the smoothed response.
    """
    kk = np.asarray(k, dtype=float)
    rr = np.asarray(r, dtype=float)
    good = np.isfinite(kk) & np.isfinite(rr)
    kk, rr = kk[good], rr[good]
    if kk.size < 2:
        return math.inf, math.nan
    if not (math.isfinite(band) and band >= 0.0):
        msg = f'band: must be finite and >= 0, got {band!r}'
        raise ValueError(msg)
    sig = noise_sigma(rr) if sigma is None else float(sigma)
    if not (math.isfinite(sig) and sig >= 0.0):
        msg = f'sigma: must be finite and >= 0, got {sigma!r}'
        raise ValueError(msg)
    rs = moving_average(rr, smooth)
    rise = _first_crossing(kk, rs, rise_fraction)
    h = band * sig / math.sqrt(smooth)
    crossed = np.nonzero(rs >= 1.0 - h)[0]
    if not crossed.size:
        return rise, 0.0
    peak, since = -math.inf, 0
    for value in rs[int(crossed[0]) :]:
        if value < peak - h or (h == 0.0 and value < peak) or since >= hold:
            break
        if value > peak:
            peak, since = float(value), 0
        else:
            since += 1
    return rise, max(0.0, peak - 1.0)


def raw_step_measures(k: npt.ArrayLike, r: npt.ArrayLike) -> tuple[float, float]:
    """The ``'peak'`` measure with its default filter: :func:`first_peak_measures`."""
    return first_peak_measures(k, r)


def _fit_measures(
    fit: StepFit, span: float, *, rise_fraction: float = RISE_FRACTION
) -> tuple[float, float]:
    """Rise time (grid of 1/50 sample) and overshoot of the fitted curve within ``[0, span]``
    samples."""
    grid = np.linspace(0.0, span, int(span * 50) + 1)
    curve = second_order_step(grid, fit.gain, fit.zeta, fit.omega, fit.delay)
    above = np.nonzero(curve >= rise_fraction)[0]
    rise = float(grid[above[0]]) if above.size else math.inf
    return rise, max(0.0, float(curve.max()) - 1.0)


@dataclass(frozen=True, slots=True)
class StepMeasures:
    """τ63 (``rise``, samples since the step; inf when not reached) and the ``overshoot``
    (fraction of the step) by ``method`` (``'fit'``, ``'peak'`` or ``'peak (fit failed)'``);
    ``fit_rms`` the fit's residual (NaN for ``'peak'``)."""

    rise: float
    overshoot: float
    method: str
    fit_rms: float


def step_measures(
    k: npt.ArrayLike,
    r: npt.ArrayLike,
    method: str = DEFAULT_STEP_MEASURE,
    *,
    smooth: int = PEAK_SMOOTH,
    band: float = PEAK_BAND,
    rise_fraction: float = RISE_FRACTION,
) -> StepMeasures:
    """τ63 and the overshoot of a normalised step response by one of :data:`STEP_MEASURES`.

    ``'fit'`` falls back to the ``'peak'`` values (method ``'peak (fit failed)'``) when the
    fit fails; ``smooth`` and ``band`` are the ``'peak'`` filter (:func:`first_peak_measures`),
    ``rise_fraction`` the rise-time level of both.
    """
    if method not in STEP_MEASURES:
        msg = f'step measure: must be one of {", ".join(STEP_MEASURES)}, got {method!r}'
        raise ValueError(msg)
    rise, ov = first_peak_measures(k, r, smooth=smooth, band=band, rise_fraction=rise_fraction)
    if method == 'peak':
        return StepMeasures(rise, ov, 'peak', math.nan)
    kk = np.asarray(k, dtype=float)
    fit = fit_step_response(kk, r)
    if not fit.ok:
        return StepMeasures(rise, ov, 'peak (fit failed)', math.nan)
    span = float(np.nanmax(kk)) if kk.size else 0.0
    f_rise, f_ov = _fit_measures(fit, span, rise_fraction=rise_fraction)
    return StepMeasures(f_rise, f_ov, 'fit', fit.rms)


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
