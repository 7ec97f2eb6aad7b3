"""Closed-loop performance measures per setpoint step and per regulatory period (ROS-free).

A run is cut into *segments* of constant setpoint: a segment that starts where the setpoint
changes (sample ``k0 > 0``) is a **step** (servo) segment; the first segment, and any segment
started by an extra break (a disturbance onset, for example), is a **regulatory** period.
Each segment runs up to the sample before the next change (or the end of the run).

For a segment ``k0 <= k < k1`` with error ``e(k) = w(k) - y(k)``, sample time ``Ts`` and
``t_k = (k - k0) Ts`` (rectangle rule, the sampled signals held over each sample)::

    IAE  = Ts sum |e(k)|            ISE = Ts sum e(k)^2            ITAE = Ts sum t_k |e(k)|

Step segments, with step ``Δ = w(k0) - w(k0 - 1)``:

- rise time (63 %) and overshoot: the supervisor's step-response measures
  (:func:`gpc_ros.supervision.step_response.step_measures`) on the normalised response
  ``(y(k) - w(k0 - 1)) / Δ`` of the segment, by the measure ``step_measure`` names (``'fit'``,
  the default and the supervisor's: the fitted second-order curve; ``'peak'``: the thesis'
  first 63 % crossing and first peak after the first crossing of ``w(k0)``, after a 3-sample
  moving average, the peak ending 2 σ below its running maximum or after 4 samples without
  a new one; :func:`gpc_ros.supervision.step_response.first_peak_measures`). The overshoot is
  a fraction (0.2 is 20 %); the rise level is the thesis' 63 % (``RISE_FRACTION``, a
  first-order lag reaches it at ``t = -τ ln 0.37 = 0.994 τ``); NaN if never reached. The
  table's header names the measure. Before issue 15 the overshoot was the largest
  excursion over the whole segment, noise and disturbance responses included;
- settling time (2 % band): ``t_k`` of the first sample from which ``|y - w(k0)| <= 0.02 |Δ|``
  holds to the end of the segment; NaN if the last sample is outside the band.

Levels are relative to the *setpoint* step, not to ``y(k0)``, so noise at the step instant
does not move the thresholds. Regulatory periods report NaN for these three, and the peak
error ``max |e|`` instead (step segments report it too).

Control activity over the segment: the variance of ``u`` (population variance, ``np.var``) and
the total variation ``TV = sum |u(k) - u(k-1)|`` including the move into the segment
(``k = k0``) when ``k0 > 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from gpc_ros.supervision.step_response import (
    DEFAULT_STEP_MEASURE,
    PEAK_SMOOTH,
    RISE_FRACTION,
    STEP_MEASURES,
    step_measures,
)

__all__ = [
    'REGULATORY',
    'RISE_FRACTION',
    'SETTLING_BAND',
    'STEP',
    'Segment',
    'SegmentMetrics',
    'format_table',
    'measure',
    'segment_metrics',
    'segments',
    'step_columns',
    'target_verdicts',
]

SETTLING_BAND = 0.02
"""The settling band: 2 % of the step."""

STEP = 'step'
REGULATORY = 'regulatory'

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Segment:
    """Samples ``start <= k < stop`` at constant setpoint ``setpoint``.

    ``step`` is the setpoint change that starts the segment (0.0 for a regulatory period).
    """

    kind: str
    start: int
    stop: int
    setpoint: float
    step: float

    @property
    def samples(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True, slots=True)
class SegmentMetrics:
    """The measures of one segment (times in seconds from the segment start)."""

    kind: str
    start: int
    stop: int
    start_s: float
    setpoint: float
    step: float
    iae: float
    ise: float
    itae: float
    peak_error: float
    overshoot: float
    rise_time_s: float
    settling_time_s: float
    u_variance: float
    u_total_variation: float
    step_measure: str = DEFAULT_STEP_MEASURE
    """The measure of ``rise_time_s`` and ``overshoot`` (``'fit'``, ``'peak'``, or
    ``'peak (fit failed)'`` where the fit failed on this segment)."""

    def as_dict(self) -> dict[str, object]:
        """A JSON-friendly dict (NaN stays NaN)."""
        return asdict(self)


def _as_array(name: str, values: npt.ArrayLike) -> FloatArray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        msg = f'{name}: expected a 1-D sequence, got shape {array.shape}'
        raise ValueError(msg)
    return array


def _hold_rejected(y: FloatArray) -> FloatArray:
    """``y`` with each NaN (a reading the plant's screen rejected,
    :mod:`gpc_ros.supervision.screen`, or an outside plant's missed sample) held at the last
    finite reading before it, as the loop held on it; leading NaNs (an outside plant's first
    samples missed) take the first finite reading; all NaN stays."""
    nan = np.isnan(y)
    if not nan.any() or nan.all():
        return y
    last = np.where(nan, 0, np.arange(y.size))
    last[0] = int(np.argmax(~nan))  # the first finite reading
    np.maximum.accumulate(last, out=last)
    return y[last]


def segments(w: npt.ArrayLike, *, breaks: Iterable[int] = ()) -> list[Segment]:
    """Cut a run into segments of constant setpoint.

    Parameters
    ----------
    w
        The setpoint at every sample.
    breaks
        Extra samples that start a regulatory period (disturbance onsets); a break at a
        setpoint change is ignored (the step segment wins).

    Returns
    -------
    list of Segment
        In order, covering every sample exactly once.
    """
    setpoint = _as_array('w', w)
    n = setpoint.size
    if n == 0:
        return []
    if not np.all(np.isfinite(setpoint)):
        msg = 'w: the setpoint must be finite at every sample'
        raise ValueError(msg)
    changes = {int(k) for k in np.flatnonzero(np.diff(setpoint) != 0.0) + 1}
    extra = set()
    for k in breaks:
        if not 0 <= int(k) < n:
            msg = f'breaks: sample {k} is outside the run (0..{n - 1})'
            raise ValueError(msg)
        extra.add(int(k))
    starts = sorted(changes | extra | {0})
    out = []
    for i, k0 in enumerate(starts):
        k1 = starts[i + 1] if i + 1 < len(starts) else n
        if k0 in changes:
            out.append(
                Segment(STEP, k0, k1, float(setpoint[k0]), float(setpoint[k0] - setpoint[k0 - 1]))
            )
        else:
            out.append(Segment(REGULATORY, k0, k1, float(setpoint[k0]), 0.0))
    return out


def measure(
    segment: Segment,
    y: FloatArray,
    u: FloatArray,
    w: FloatArray,
    sample_time_s: float,
    *,
    rise_fraction: float = RISE_FRACTION,
    settling_band: float = SETTLING_BAND,
    step_measure: str = DEFAULT_STEP_MEASURE,
    smooth: int = PEAK_SMOOTH,
) -> SegmentMetrics:
    """The measures of one segment (see the module docstring for the definitions)."""
    k0, k1 = segment.start, segment.stop
    ts = sample_time_s
    ys, us = y[k0:k1], u[k0:k1]
    e = w[k0:k1] - ys
    t = np.arange(ys.size, dtype=float) * ts
    abs_e = np.abs(e)
    iae = float(ts * abs_e.sum())  # IAE = Ts Σ|e|
    ise = float(ts * np.dot(e, e))  # ISE = Ts Σ e²
    itae = float(ts * np.dot(t, abs_e))  # ITAE = Ts Σ t|e|
    peak = float(abs_e.max()) if abs_e.size else math.nan
    overshoot = rise = settle = math.nan
    method = step_measure
    if segment.kind == STEP and segment.step != 0.0:
        size = abs(segment.step)
        before = segment.setpoint - segment.step
        k = np.arange(ys.size, dtype=float)
        sm = step_measures(
            k,
            (ys - before) / segment.step,
            step_measure,
            smooth=smooth,
            rise_fraction=rise_fraction,
        )
        overshoot, method = sm.overshoot, sm.method
        rise = sm.rise * ts if math.isfinite(sm.rise) else math.nan
        outside = np.flatnonzero(np.abs(ys - segment.setpoint) > settling_band * size)
        if outside.size == 0:
            settle = 0.0
        elif outside[-1] + 1 < ys.size:
            settle = float(t[outside[-1] + 1])
    u_prev = u[k0 - 1 : k1] if k0 > 0 else us  # TV includes the move into the segment
    return SegmentMetrics(
        kind=segment.kind,
        start=k0,
        stop=k1,
        start_s=k0 * ts,
        setpoint=segment.setpoint,
        step=segment.step,
        iae=iae,
        ise=ise,
        itae=itae,
        peak_error=peak,
        overshoot=overshoot,
        rise_time_s=float(rise),
        settling_time_s=float(settle),
        u_variance=float(np.var(us)) if us.size else math.nan,
        u_total_variation=float(np.abs(np.diff(u_prev)).sum()),
        step_measure=method,
    )


def segment_metrics(
    y: npt.ArrayLike,
    w: npt.ArrayLike,
    u: npt.ArrayLike,
    sample_time_s: float,
    *,
    breaks: Iterable[int] = (),
    rise_fraction: float = RISE_FRACTION,
    settling_band: float = SETTLING_BAND,
    window: tuple[int, int] | None = None,
    step_measure: str = DEFAULT_STEP_MEASURE,
    smooth: int = PEAK_SMOOTH,
) -> list[SegmentMetrics]:
    """Measures of every segment of a run.

    Parameters
    ----------
    y, w, u
        Output, setpoint and control signal, one entry per sample (equal lengths).
    sample_time_s
        Sample time Ts.
    breaks
        Extra regulatory-period starts (see :func:`segments`).
    rise_fraction, settling_band
        The rise-time level and settling band as fractions of the step.
    window
        Measure only samples ``k0 <= k < k1``: the run's segments clipped to the window (a
        segment that starts before ``k0`` is measured from ``k0`` as a regulatory period; one
        that starts at ``k0`` keeps its kind; times stay relative to each segment's start).
        The whole run is still validated and segmented.
    step_measure, smooth
        The rise-time and overshoot measure (``'fit'`` or ``'peak'``) and the ``'peak'``
        measure's moving average (samples, odd; 1: none).

    Raises
    ------
    ValueError
        Unequal lengths, non-finite values (a NaN in ``y`` after a finite one is a reading
        the plant's screen rejected: it is held at the last finite reading, as the loop held
        on it), a non-positive sample time or fractions outside (0, 1).
    """
    y_arr, w_arr, u_arr = _hold_rejected(_as_array('y', y)), _as_array('w', w), _as_array('u', u)
    if not y_arr.size == w_arr.size == u_arr.size:
        msg = f'y, w, u: need equal lengths, got {y_arr.size}, {w_arr.size}, {u_arr.size}'
        raise ValueError(msg)
    if not (math.isfinite(sample_time_s) and sample_time_s > 0.0):
        msg = f'sample_time_s: must be positive and finite, got {sample_time_s!r}'
        raise ValueError(msg)
    for name, value in (('rise_fraction', rise_fraction), ('settling_band', settling_band)):
        if not 0.0 < value < 1.0:
            msg = f'{name}: must be in (0, 1), got {value!r}'
            raise ValueError(msg)
    if step_measure not in STEP_MEASURES:
        msg = f'step_measure: must be one of {", ".join(STEP_MEASURES)}, got {step_measure!r}'
        raise ValueError(msg)
    if not (isinstance(smooth, int) and smooth >= 1 and smooth % 2 == 1):
        msg = f'smooth: must be an odd number of samples >= 1, got {smooth!r}'
        raise ValueError(msg)
    for name, array in (('y', y_arr), ('u', u_arr)):
        if not np.all(np.isfinite(array)):
            msg = f'{name}: contains non-finite values'
            raise ValueError(msg)
    cut = segments(w_arr, breaks=breaks)
    if window is not None:
        cut = _clip(cut, window, y_arr.size)
    return [
        measure(
            seg,
            y_arr,
            u_arr,
            w_arr,
            sample_time_s,
            rise_fraction=rise_fraction,
            settling_band=settling_band,
            step_measure=step_measure,
            smooth=smooth,
        )
        for seg in cut
    ]


def _clip(cut: Sequence[Segment], window: tuple[int, int], n: int) -> list[Segment]:
    k0, k1 = int(window[0]), int(window[1])
    if not 0 <= k0 < k1 <= n:
        msg = f'window: need 0 <= k0 < k1 <= {n}, got {window!r}'
        raise ValueError(msg)
    out = []
    for seg in cut:
        start, stop = max(seg.start, k0), min(seg.stop, k1)
        if start >= stop:
            continue
        if start > seg.start:  # cut into: what is left is measured as a regulatory period
            seg = Segment(REGULATORY, start, stop, seg.setpoint, 0.0)
        else:
            seg = Segment(seg.kind, start, stop, seg.setpoint, seg.step)
        out.append(seg)
    return out


def _cell(value: float, fmt: str) -> str:
    return '-' if math.isnan(value) else format(value, fmt)


def _percent(fraction: float) -> str:
    return '-' if math.isnan(fraction) else f'{100.0 * fraction:.1f} %'


def step_columns(step_measure: str = DEFAULT_STEP_MEASURE) -> tuple[str, str]:
    """The headers of the overshoot and rise-time columns: they name the measure."""
    return f'overshoot ({step_measure})', f'τ63 ({step_measure}) [s]'


@dataclass(frozen=True, slots=True)
class Targets:
    """The performance supervisor's targets, shown beside what a results table measured: the
    63 % rise time (s) and the overshoot limit (a fraction) of a setpoint step, and the
    variance of u in regulation (S_u², 10.3.3). None: not a target of the run.

    ``variance_measured``: per segment, the supervisor's own S_u² at the segment's last sample
    (the table's var(u) is the plain variance over the whole segment, step responses and load
    responses included: not what the supervisor holds at its target); empty when unknown.
    """

    rise_time_s: float | None = None
    overshoot: float | None = None
    variance: float | None = None
    variance_measured: tuple[float, ...] = ()


TARGET_TOLERANCE = 0.2
"""A target is met when the end value is within this fraction of it (±20 %, issue 15)."""

END_SEGMENTS = 3
"""The end value of a measure: its median over this many last segments that have it."""


def target_verdicts(rows: Sequence[SegmentMetrics], targets: Targets) -> list[str]:
    """One line per target: the end value (the median of the last :data:`END_SEGMENTS`
    step segments' τ63, of the last segments' S_u²), the target and whether it is met within
    ±:data:`TARGET_TOLERANCE`, as the supervisor study judges it."""
    lines = []

    def verdict(name: str, values: Sequence[float], target: float, unit: str) -> str:
        tail = [v for v in values if math.isfinite(v)][-END_SEGMENTS:]
        if not tail:
            return f'{name} target {target:.4g}{unit}: not measured'
        end = float(np.median(tail))
        met = abs(end - target) <= TARGET_TOLERANCE * target
        word = 'met' if met else 'not met'
        return (
            f'{name} target {target:.4g}{unit}: {word} (the median of the last {len(tail)} '
            f'is {end:.4g}{unit}, ±{TARGET_TOLERANCE:.0%} allowed)'
        )

    if targets.rise_time_s is not None:
        rises = [r.rise_time_s for r in rows if r.kind == STEP]
        lines.append(verdict('τ63', rises, targets.rise_time_s, ' s'))
    if targets.variance is not None and targets.variance_measured:
        lines.append(verdict('S_u²', targets.variance_measured, targets.variance, ''))
    return lines


def format_table(
    rows: Sequence[SegmentMetrics],
    step_measure: str = DEFAULT_STEP_MEASURE,
    *,
    constraints: Sequence[tuple[int, int]] | None = None,
    targets: Targets | None = None,
) -> str:
    """A plain-text results table: one line per segment.

    ``step_measure`` is the measure the rows were computed with; the overshoot and rise-time
    headers name it, and a step segment measured otherwise (the fit failed) is marked ``*``.
    ``constraints``: per segment, the constrained GPC's samples with at least one active limit
    and its QP fallbacks (columns ``active`` and ``fallback``; none without it).
    ``targets``: beside the overshoot its ``limit``, beside τ63 its ``target`` (on step
    segments), after var(u) the supervisor's ``S_u²`` and its ``target`` (every segment);
    only the columns of the targets the run has.
    """
    ov_head, rise_head = step_columns(step_measure)
    aim = targets or Targets()
    s_u2 = aim.variance is not None and len(aim.variance_measured) == len(rows)

    def column(title: str, shown: bool) -> str:
        return f' {title:>7}' if shown else ''

    header = (
        f'{"segment":>7} {"kind":<10} {"t0 [s]":>9} {"w":>9} {"step":>8} {"IAE":>10} '
        f'{"ISE":>10} {ov_head:>15}{column("limit", aim.overshoot is not None)} '
        f'{rise_head:>15}{column("target", aim.rise_time_s is not None)} '
        f'{"settle [s]":>10} {"var(u)":>10}{column("S_u²", s_u2)}'
        f'{column("target", aim.variance is not None)} {"TV(u)":>9}'
    )
    if constraints is not None:
        header += f' {"active":>7} {"fallback":>8}'
    lines = [header, '-' * len(header)]
    other = False
    for i, r in enumerate(rows):
        mark = ' '
        if r.kind == STEP and r.step_measure != step_measure:
            mark, other = '*', True
        step = r.kind == STEP
        limit = _percent(aim.overshoot) if aim.overshoot is not None and step else '-'
        rise = _cell(aim.rise_time_s, '.4g') if aim.rise_time_s is not None and step else '-'
        line = (
            f'{i:>7} {r.kind:<10} {r.start_s:>9.4g} {r.setpoint:>9.4g} {r.step:>8.3g} '
            f'{r.iae:>10.4g} {r.ise:>10.4g} '
            f'{_percent(r.overshoot):>14}{mark}{column(limit, aim.overshoot is not None)} '
            f'{_cell(r.rise_time_s, ".4g"):>14}{mark}{column(rise, aim.rise_time_s is not None)} '
            f'{_cell(r.settling_time_s, ".4g"):>10} {r.u_variance:>10.4g}'
        )
        if s_u2:
            line += column(_cell(aim.variance_measured[i], '.4g'), True)
        if aim.variance is not None:
            line += column(f'{aim.variance:.4g}', True)
        line += f' {r.u_total_variation:>9.4g}'
        if constraints is not None:
            active, fallback = constraints[i]
            line += f' {active:>7} {fallback:>8}'
        lines.append(line)
    if other:
        lines.append(f'* measured otherwise: {step_measure} failed on this segment (first peak)')
    return '\n'.join(lines)
