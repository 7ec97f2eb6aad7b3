"""Performance measures against hand-computed step responses and closed forms."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from gpc_ros.sim.metrics import (
    REGULATORY,
    RISE_FRACTION,
    STEP,
    SegmentMetrics,
    Targets,
    format_table,
    segment_metrics,
    segments,
    target_verdicts,
)


def _first_order(n: int, k0: int, tau_samples: int, w0: float, w1: float) -> np.ndarray:
    """y = w0 before k0, then w0 + Δ (1 - exp(-(k - k0) Ts / τ)), τ = tau_samples Ts."""
    k = np.arange(n)
    a = math.exp(-1.0 / tau_samples)
    rel = np.where(k >= k0, 1.0 - a ** np.maximum(k - k0, 0), 0.0)
    return w0 + (w1 - w0) * rel


# The thesis measure without its noise filter: these closed forms check the definitions.
EXACT: dict[str, Any] = {'step_measure': 'peak', 'smooth': 1}


def test_segmentation_from_the_setpoint_sequence() -> None:
    w = np.array([0.0] * 5 + [1.0] * 5 + [1.0] * 3 + [-2.0] * 4)
    segs = segments(w, breaks=[12])
    assert [(s.kind, s.start, s.stop, s.setpoint, s.step) for s in segs] == [
        (REGULATORY, 0, 5, 0.0, 0.0),
        (STEP, 5, 12, 1.0, 1.0),
        (REGULATORY, 12, 13, 1.0, 0.0),
        (STEP, 13, 17, -2.0, -3.0),
    ]
    assert segments([]) == []
    with pytest.raises(ValueError, match='breaks'):
        segments(w, breaks=[17])


def test_first_order_rise_time_is_tau_without_overshoot() -> None:
    ts, tau_samples, k0, n = 0.5, 20, 10, 400
    w = np.where(np.arange(n) >= k0, 3.0, 1.0)
    y = _first_order(n, k0, tau_samples, 1.0, 3.0)
    regulatory, step = segment_metrics(y, w, np.zeros(n), ts, **EXACT)
    assert regulatory.kind == REGULATORY and math.isnan(regulatory.overshoot)
    assert regulatory.iae == 0.0
    assert step.kind == STEP and step.step == 2.0
    assert step.step_measure == 'peak'
    # -τ ln 0.37, linearly interpolated between samples: the chord of the exponential lies
    # within (1/8) Δk² |r''|/|r'| = 1/(8 τ) = 0.006 samples of it
    assert step.rise_time_s == pytest.approx(-tau_samples * math.log(0.37) * ts, abs=0.01 * ts)
    assert step.overshoot == 0.0
    # 2 % band: the first k with exp(-k/τ) <= 0.02, i.e. k = ceil(τ ln 50).
    assert step.settling_time_s == math.ceil(tau_samples * math.log(50.0)) * ts
    # Downward step: the same numbers by symmetry.
    down = segment_metrics(-y, -w, np.zeros(n), ts, **EXACT)[1]
    assert down.rise_time_s == step.rise_time_s
    assert down.settling_time_s == step.settling_time_s


def test_rise_level_is_one_minus_inverse_e() -> None:
    """The supervisor's level, the thesis' "63 %" (before issue 15 the table used 1 - e^-1)."""
    assert RISE_FRACTION == 0.63


def test_second_order_overshoot_matches_damping() -> None:
    zeta, wn = 0.3, 2.0
    wd = wn * math.sqrt(1.0 - zeta**2)
    ts = (math.pi / wd) / 200.0  # the peak time π/ωd falls on a sample
    n, k0 = 2000, 1
    t = np.maximum(np.arange(n) - k0, 0) * ts
    phi = math.acos(zeta)
    y = 1.0 - np.exp(-zeta * wn * t) * np.sin(wd * t + phi) / math.sqrt(1.0 - zeta**2)
    y[:k0] = 0.0
    w = np.where(np.arange(n) >= k0, 1.0, 0.0)
    step = segment_metrics(y, w, np.zeros(n), ts, **EXACT)[1]
    expected = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    assert step.overshoot == pytest.approx(expected, rel=1e-9)
    # Settling: the 2 % envelope bound exp(-ζωn t)/√(1-ζ²) <= 0.02 is an upper bound.
    envelope = -math.log(0.02 * math.sqrt(1.0 - zeta**2)) / (zeta * wn)
    assert 0.5 * envelope < step.settling_time_s <= envelope + ts


def test_integral_errors_of_an_exponential_in_closed_form() -> None:
    # e(k) = E a^k over N samples: IAE = Ts E (1 - a^N)/(1 - a), ISE = Ts E² (1 - a^2N)/(1 - a²),
    # ITAE = Ts² E Σ_{k<N} k a^k = Ts² E a (1 - N a^(N-1) + (N-1) a^N) / (1 - a)².
    ts, a, size, n = 0.2, 0.9, 2.0, 60
    k = np.arange(n)
    w = np.full(n, 5.0)
    y = w - size * a**k
    (reg,) = segment_metrics(y, w, np.zeros(n), ts)
    assert reg.iae == pytest.approx(ts * size * (1 - a**n) / (1 - a), rel=1e-12)
    assert reg.ise == pytest.approx(ts * size**2 * (1 - a ** (2 * n)) / (1 - a**2), rel=1e-12)
    itae = ts**2 * size * a * (1 - n * a ** (n - 1) + (n - 1) * a**n) / (1 - a) ** 2
    assert reg.itae == pytest.approx(itae, rel=1e-12)
    assert reg.peak_error == size


def test_control_variance_and_total_variation() -> None:
    w = np.array([0.0, 0.0, 1.0, 1.0, 1.0])
    u = np.array([0.0, 0.0, 4.0, 2.0, 3.0])
    first, step = segment_metrics(np.zeros(5), w, u, 1.0)
    assert first.u_variance == 0.0 and first.u_total_variation == 0.0
    assert step.u_variance == pytest.approx(np.var([4.0, 2.0, 3.0]))
    assert step.u_total_variation == 4.0 + 2.0 + 1.0  # the move into the segment counts


def test_unsettled_and_never_risen_are_nan() -> None:
    w = np.array([0.0, 1.0, 1.0, 1.0])
    (_, step) = segment_metrics(np.array([0.0, 0.1, 0.2, 0.3]), w, np.zeros(4), 1.0, **EXACT)
    assert math.isnan(step.rise_time_s) and math.isnan(step.settling_time_s)
    table = format_table([step], 'peak')
    assert 'step' in table and table.splitlines()[2].split()[-4] == '-'


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'y': [0.0, 1.0], 'w': [0.0], 'u': [0.0]}, 'equal lengths'),
        ({'y': [0.0], 'w': [0.0], 'u': [math.nan]}, 'u: contains'),
        ({'y': [0.0], 'w': [0.0], 'u': [0.0], 'sample_time_s': 0.0}, 'sample_time_s'),
        ({'y': [0.0], 'w': [0.0], 'u': [0.0], 'settling_band': 1.5}, 'settling_band'),
    ],
)
def test_validation(kwargs: dict[str, object], match: str) -> None:
    args = {'sample_time_s': 1.0, **kwargs}
    with pytest.raises(ValueError, match=match):
        segment_metrics(**args)  # type: ignore[arg-type]


def test_window_clips_the_segments_of_the_whole_run() -> None:
    ts, n = 1.0, 60
    w = np.where(np.arange(n) >= 20, 2.0, 0.0)
    y = _first_order(n, 20, 5, 0.0, 2.0)
    u = np.sin(np.arange(n))
    whole = segment_metrics(y, w, u, ts)
    # A window starting at the step keeps the step, its measures and the move into it (TV).
    (step,) = segment_metrics(y, w, u, ts, window=(20, 60))
    assert step == whole[1]
    # A window cutting into the step measures the rest as a regulatory period from k0.
    first, rest = segment_metrics(y, w, u, ts, window=(10, 30))
    assert (first.kind, first.start, first.stop) == (REGULATORY, 10, 20)
    assert (rest.kind, rest.start, rest.stop) == (STEP, 20, 30)
    (cut,) = segment_metrics(y, w, u, ts, window=(25, 60))
    assert (cut.kind, cut.start, cut.start_s) == (REGULATORY, 25, 25.0)
    assert cut.iae == pytest.approx(ts * np.abs(w[25:] - y[25:]).sum())
    assert cut.u_total_variation == pytest.approx(np.abs(np.diff(u[24:])).sum())
    with pytest.raises(ValueError, match='window'):
        segment_metrics(y, w, u, ts, window=(30, 30))


def test_a_rejected_reading_is_measured_as_held() -> None:
    """NaN in y after a finite reading (the screen's rejection, an outside plant's missed
    sample) counts as the last finite reading, as the loop held on it; NaN before any reading
    (an outside plant's first samples missed) counts as the first reading; all NaN is an
    error."""
    ts, n = 1.0, 60
    w = np.where(np.arange(n) >= 20, 2.0, 0.0)
    y = _first_order(n, 20, 5, 0.0, 2.0)
    u = np.sin(np.arange(n))
    rejected, held = y.copy(), y.copy()
    rejected[[25, 26, 40]] = math.nan
    held[[25, 26]], held[40] = y[24], y[39]
    assert segment_metrics(rejected, w, u, ts) == segment_metrics(held, w, u, ts)
    rejected[[0, 1]] = math.nan
    held[[0, 1]] = y[2]
    assert segment_metrics(rejected, w, u, ts) == segment_metrics(held, w, u, ts)
    with pytest.raises(ValueError, match='y: contains'):
        segment_metrics(np.full(n, math.nan), w, u, ts)


def _segment(kind: str, rise_s: float) -> SegmentMetrics:
    nan = math.nan
    return SegmentMetrics(
        kind, 0, 10, 0.0, 1.0, 1.0, nan, nan, nan, nan, nan, rise_s, nan, nan, nan
    )


def test_target_verdicts_judge_the_median_of_the_last_three() -> None:
    """τ63 from the last three step segments (regulatory ones and NaN skipped), S_u² from the
    last three segments, each met within ±20 % of its target or not."""
    rows = [_segment(STEP, 90.0), _segment(STEP, 33.0), _segment(REGULATORY, math.nan)]
    rows += [_segment(STEP, math.nan), _segment(STEP, 29.0), _segment(STEP, 35.5)]
    targets = Targets(rise_time_s=30.0, variance=0.25, variance_measured=(9.0, 0.2, 0.4, 0.6))
    rise, variance = target_verdicts(rows, targets)
    assert rise == 'τ63 target 30 s: met (the median of the last 3 is 33 s, ±20% allowed)'
    assert variance.startswith('S_u² target 0.25: not met (the median of the last 3 is 0.4,')
    far = target_verdicts(rows[:2], Targets(rise_time_s=30.0))
    assert far == ['τ63 target 30 s: not met (the median of the last 2 is 61.5 s, ±20% allowed)']
    assert target_verdicts(rows[2:4], Targets(rise_time_s=30.0)) == [
        'τ63 target 30 s: not measured'
    ]
    assert target_verdicts(rows, Targets()) == []
