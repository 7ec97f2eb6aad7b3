"""The step-response measures of :mod:`gpc_ros.supervision.step_response` (issue 15 item 3).

Known values from the closed form of a second-order step response (``second_order_step``):
overshoot ``exp(-πζ/√(1-ζ²))`` (ζ < 1, 0 otherwise) and τ63 the root of ``s(t) = 0.63``
(Brent's method on the closed form). Each measure is checked on noisy copies; the results
table is checked on a noisy step segment with a disturbance step inside it (the old 'largest
excursion' overshoot).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from gpc_ros.sim.metrics import format_table, segment_metrics, step_columns
from gpc_ros.supervision.step_response import (
    DEFAULT_STEP_MEASURE,
    RISE_FRACTION,
    STEP_MEASURES,
    first_peak_measures,
    moving_average,
    noise_sigma,
    second_order_step,
    step_measures,
)

N, OMEGA, DELAY = 40, 0.3, 1.5  # 40-sample window, ω = 0.3 rad/sample, 1.5-sample delay
SIGMA = 0.03  # noise, 3 % of the step
REALISATIONS = 50


def closed_form(zeta: float) -> tuple[float, float]:
    """(τ63 in samples, overshoot) of ``second_order_step(k, 1, ζ, OMEGA, DELAY)``."""
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2)) if zeta < 1.0 else 0.0
    rise = brentq(
        lambda t: float(second_order_step(t, 1.0, zeta, OMEGA, DELAY)) - RISE_FRACTION, DELAY, N
    )
    return float(rise), overshoot


def test_the_default_is_the_fit() -> None:
    assert DEFAULT_STEP_MEASURE == 'fit'
    assert set(STEP_MEASURES) == {'fit', 'peak'}


@pytest.mark.parametrize('zeta', [0.3, 0.456, 0.6, 1.0, 1.5])
def test_fit_recovers_a_clean_second_order_response(zeta: float) -> None:
    """Without noise the fitted curve is the response: τ63 within 0.05 samples (the curve's
    grid is 1/50 sample), the overshoot within 0.002. Measured: 0.002-0.018 samples, 0.0000."""
    k = np.arange(float(N))
    rise, overshoot = closed_form(zeta)
    m = step_measures(k, second_order_step(k, 1.0, zeta, OMEGA, DELAY), 'fit')
    assert m.method == 'fit'
    assert m.rise == pytest.approx(rise, abs=0.05)
    assert m.overshoot == pytest.approx(overshoot, abs=0.002)


@pytest.mark.parametrize('method', ['fit', 'peak'])
@pytest.mark.parametrize('zeta', [0.3, 0.456, 0.6, 1.0, 1.5])
def test_each_measure_on_noisy_second_order_responses(method: str, zeta: float) -> None:
    """σ = 3 % of the step, 50 realisations (seeded).

    Tolerances: every overshoot within 0.06 of the closed form (2 σ: the noise of the one
    sample the first peak rests on) and the mean within 0.02; τ63 in units of ``σ/s'``, the
    time error of one sample with noise σ on the slope ``s'`` at the 63 % level (0.15-0.71
    samples here): every τ63 within 3 of them, the mean within 0.5. Measured (max |error|,
    mean): overshoot fit 0.007-0.030, |mean| <= 0.004; peak 0.026-0.045, mean -0.015 (ζ = 0.3:
    the 3-sample average lowers the peak) to +0.014 (ζ = 1: noise above the setpoint); τ63 fit
    0.73-1.22, mean <= +0.11; peak 1.33-2.28, mean <= +0.26 (the average delays a curved rise).
    """
    k = np.arange(float(N))
    rise, overshoot = closed_form(zeta)
    truth = second_order_step(k, 1.0, zeta, OMEGA, DELAY)
    dt = 1e-4
    slope = float(
        second_order_step(rise + dt, 1.0, zeta, OMEGA, DELAY)
        - second_order_step(rise - dt, 1.0, zeta, OMEGA, DELAY)
    ) / (2 * dt)
    time_error = SIGMA / slope
    rng = np.random.default_rng(7)
    ov_err, rise_err = [], []
    for _ in range(REALISATIONS):
        m = step_measures(k, truth + SIGMA * rng.standard_normal(N), method)
        assert m.method == method
        ov_err.append(m.overshoot - overshoot)
        rise_err.append((m.rise - rise) / time_error)
    ov, rel = np.array(ov_err), np.array(rise_err)
    assert np.abs(ov).max() < 2 * SIGMA
    assert abs(ov.mean()) < 0.02
    assert np.abs(rel).max() < 3.0
    assert abs(rel.mean()) < 0.5


def test_the_fit_is_closer_than_the_first_peak_at_the_tanks_noise() -> None:
    """The reason for the default: on the stirred tank (σ 0.6 degC on a 5 degC step, 0.12 of
    the step) over the supervisor's 13-sample window, a critically damped response (true
    overshoot 0) reads 4.4 % by the first peak and 2.5 % by the fit on average (200
    realisations; RMS 0.066 and 0.045), and τ63 is closer by the fit (RMS 0.44 against 0.52
    samples). Asserted: the fit's mean overshoot and both RMS errors are the smaller."""
    k = np.arange(13.0)
    zeta, omega, delay = 1.0, 0.6, 0.5
    truth = second_order_step(k, 1.0, zeta, omega, delay)
    grid = np.linspace(0.0, 12.0, 120001)
    rise = float(
        grid[np.argmax(second_order_step(grid, 1.0, zeta, omega, delay) >= RISE_FRACTION)]
    )
    rng = np.random.default_rng(0)
    got: dict[str, list[tuple[float, float]]] = {'fit': [], 'peak': []}
    for _ in range(200):
        r = truth + 0.12 * rng.standard_normal(k.size)
        for method, values in got.items():
            m = step_measures(k, r, method)
            values.append((min(m.rise, 13.0) - rise, m.overshoot))
    fit, peak = np.array(got['fit']), np.array(got['peak'])
    assert fit[:, 1].mean() < peak[:, 1].mean()
    rms = {name: np.sqrt((v**2).mean(axis=0)) for name, v in (('fit', fit), ('peak', peak))}
    assert rms['fit'][0] < rms['peak'][0] and rms['fit'][1] < rms['peak'][1]


def test_first_peak_ends_at_the_band() -> None:
    """A noise-free response that crosses 1, peaks at 1.2, dips 0.1 and rises again to 1.5
    (a later disturbance): the first peak is 20 % with a band below the dip, the later one
    only when the band is wider than the dip."""
    r = np.array([0.0, 0.5, 0.9, 1.1, 1.2, 1.15, 1.1, 1.2, 1.35, 1.5, 1.5])
    k = np.arange(float(r.size))
    assert first_peak_measures(k, r, smooth=1, sigma=0.0)[1] == pytest.approx(0.2)
    assert first_peak_measures(k, r, smooth=1, band=2.0, sigma=0.04)[1] == pytest.approx(0.2)
    assert first_peak_measures(k, r, smooth=1, band=2.0, sigma=0.06)[1] == pytest.approx(0.5)
    # never reaching the setpoint: no overshoot; never reaching 63 %: inf
    assert first_peak_measures(k, 0.5 * r / r.max(), smooth=1) == (math.inf, 0.0)


def test_moving_average_and_noise_sigma() -> None:
    assert np.array_equal(moving_average([1.0, 2.0, 6.0], 3), [1.5, 3.0, 4.0])
    assert np.array_equal(moving_average([1.0, 2.0], 1), [1.0, 2.0])
    with pytest.raises(ValueError, match='width'):
        moving_average([1.0], 2)
    rng = np.random.default_rng(3)
    ramp = np.linspace(0.0, 5.0, 2000) + 0.3 * rng.standard_normal(2000)
    assert noise_sigma(ramp) == pytest.approx(0.3, rel=0.1)  # a ramp adds nothing to Δ²
    assert noise_sigma([0.0, 1.0]) == 0.0


def test_bad_measure_and_filter_are_clear_errors() -> None:
    k, r = np.arange(10.0), np.linspace(0.0, 1.0, 10)
    with pytest.raises(ValueError, match=r"step measure.*'best'"):
        step_measures(k, r, 'best')
    with pytest.raises(ValueError, match='band'):
        first_peak_measures(k, r, band=-1.0)
    with pytest.raises(ValueError, match=r"step_measure.*'best'"):
        segment_metrics(r, np.ones(10), np.zeros(10), 1.0, step_measure='best')
    with pytest.raises(ValueError, match='smooth'):
        segment_metrics(r, np.ones(10), np.zeros(10), 1.0, smooth=2)


# -- the results table ----------------------------------------------------------------------


def _flat_segment_with_disturbance(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """w 0 -> 5 at sample 10; y reaches it in 3 samples (no overshoot), then sits at it with
    σ = 0.6 (the tank's noise, 0.12 of the step) and a +3 (60 % of the step) disturbance step
    from sample 40 to the end of the segment (no break: the table does not know of it)."""
    n, k0 = 100, 10
    k = np.arange(n)
    w = np.where(k >= k0, 5.0, 0.0)
    y = np.clip((k - k0 + 1) / 3.0, 0.0, 1.0) * 5.0
    y = y + np.where(k >= 40, 3.0, 0.0) + 0.6 * np.random.default_rng(seed).standard_normal(n)
    return y, w


def test_a_disturbance_step_is_not_the_overshoot_of_the_thesis_measure() -> None:
    """The old table: the largest excursion past the setpoint, 60 % and more here. The thesis
    measure (first peak after the first crossing, 3-sample average, 2σ band, 4-sample hold)
    reads the noise only: the smoothed noise has σ_s = 0.12/√3 = 0.069 of the step, and the
    largest of the few samples before the peak ends is about 2.5 σ_s. Asserted: median below
    0.1 and every one of 50 seeds below 0.25 (3.6 σ_s), under half the old 60 %. Measured:
    median 7.9 %, max 18.8 % (without the hold 73 %: the running maximum crept up to the
    disturbance)."""
    overshoots = []
    for seed in range(50):
        y, w = _flat_segment_with_disturbance(seed)
        step = segment_metrics(y, w, np.zeros(y.size), 8.0, step_measure='peak')[1]
        assert step.step_measure == 'peak'
        largest_excursion = float(np.max(y[10:] - 5.0)) / 5.0
        assert largest_excursion > 0.6  # what the table showed before issue 15
        overshoots.append(step.overshoot)
    assert np.median(overshoots) < 0.1
    assert max(overshoots) < 0.25


@pytest.mark.parametrize('measure', ['fit', 'peak'])
def test_table_header_names_the_measure(measure: str) -> None:
    y, w = _flat_segment_with_disturbance(0)
    rows = segment_metrics(y[:40], w[:40], np.zeros(40), 8.0, step_measure=measure)
    header = format_table(rows, measure).splitlines()[0]
    ov_head, rise_head = step_columns(measure)
    assert ov_head == f'overshoot ({measure})' and rise_head == f'τ63 ({measure}) [s]'
    assert ov_head in header and rise_head in header
    assert rows[1].step_measure == measure


def test_table_marks_a_segment_measured_otherwise() -> None:
    """Five samples are too few for the fit: the row falls back to the first peak, marked."""
    w = np.array([0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    y = np.array([0.0, 0.5, 0.9, 1.0, 1.0, 1.0])
    rows = segment_metrics(y, w, np.zeros(6), 1.0, step_measure='fit')
    assert rows[1].step_measure == 'peak (fit failed)'
    table = format_table(rows, 'fit')
    assert '*' in table.splitlines()[3] and 'fit failed' in table.splitlines()[-1]
