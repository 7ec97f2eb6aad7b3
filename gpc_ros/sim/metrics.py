"""Closed-loop performance measures per setpoint step and per regulatory period (ROS-free).

A run is cut into *segments* of constant setpoint: a segment that starts where the setpoint
changes (sample ``k0 > 0``) is a **step** (servo) segment; the first segment, and any segment
started by an extra break (a disturbance onset, for example), is a **regulatory** period.
Each segment runs up to the sample before the next change (or the end of the run).

For a segment ``k0 <= k < k1`` with error ``e(k) = w(k) - y(k)``, sample time ``Ts`` and
``t_k = (k - k0) Ts`` (rectangle rule, the sampled signals held over each sample)::

    IAE  = Ts sum |e(k)|            ISE = Ts sum e(k)^2            ITAE = Ts sum t_k |e(k)|

Step segments, with step ``Δ = w(k0) - w(k0 - 1)`` and ``s = sign(Δ)``:

- overshoot: ``max(0, max_k s (y(k) - w(k0))) / |Δ|`` (a fraction; 0.2 is 20 %);
- rise time (63 %): ``t_k`` of the first sample with ``s (y(k) - w(k0 - 1)) >= r |Δ|``, where
  ``r = 1 - e^-1 = 0.632`` (so a first-order lag reaches it at ``t = τ``); NaN if never reached;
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

RISE_FRACTION = 1.0 - math.exp(-1.0)
"""The rise-time level: 63.2 % of the step (a first-order lag reaches it at t = τ)."""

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


def _first_at_or_after(condition: npt.NDArray[np.bool_]) -> int | None:
    hits = np.flatnonzero(condition)
    return int(hits[0]) if hits.size else None


def measure(
    segment: Segment,
    y: FloatArray,
    u: FloatArray,
    w: FloatArray,
    sample_time_s: float,
    *,
    rise_fraction: float = RISE_FRACTION,
    settling_band: float = SETTLING_BAND,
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
    if segment.kind == STEP and segment.step != 0.0:
        size, sign = abs(segment.step), math.copysign(1.0, segment.step)
        before = segment.setpoint - segment.step
        # Overshoot: the largest excursion past the new setpoint, as a fraction of the step.
        overshoot = max(0.0, float(np.max(sign * (ys - segment.setpoint)))) / size
        # A relative tolerance keeps a level reached exactly (up to rounding) on its sample.
        level = rise_fraction * size * (1.0 - 1e-9)
        k_rise = _first_at_or_after(sign * (ys - before) >= level)
        rise = t[k_rise] if k_rise is not None else math.nan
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


def format_table(
    rows: Sequence[SegmentMetrics], *, constraints: Sequence[tuple[int, int]] | None = None
) -> str:
    """A plain-text results table: one line per segment.

    ``constraints``: per segment, the constrained GPC's samples with at least one active limit
    and its QP fallbacks (columns ``active`` and ``fallback``; none without it).
    """
    header = (
        f'{"segment":>7} {"kind":<10} {"t0 [s]":>9} {"w":>9} {"step":>8} {"IAE":>10} '
        f'{"ISE":>10} {"overshoot":>9} {"rise [s]":>9} {"settle [s]":>10} {"var(u)":>10} '
        f'{"TV(u)":>9}'
    )
    if constraints is not None:
        header += f' {"active":>7} {"fallback":>8}'
    lines = [header, '-' * len(header)]
    for i, r in enumerate(rows):
        line = (
            f'{i:>7} {r.kind:<10} {r.start_s:>9.4g} {r.setpoint:>9.4g} {r.step:>8.3g} '
            f'{r.iae:>10.4g} {r.ise:>10.4g} '
            f'{_percent(r.overshoot):>9} '
            f'{_cell(r.rise_time_s, ".4g"):>9} {_cell(r.settling_time_s, ".4g"):>10} '
            f'{r.u_variance:>10.4g} {r.u_total_variation:>9.4g}'
        )
        if constraints is not None:
            active, fallback = constraints[i]
            line += f' {active:>7} {fallback:>8}'
        lines.append(line)
    return '\n'.join(lines)
